/// A borrowed 8-bit gray image: `height` rows of `width` pixels, `stride` bytes apart.
#[derive(Clone, Copy, Debug)]
pub struct ImageView<'a> {
    data: &'a [u8],
    width: usize,
    height: usize,
    stride: usize,
}

/// Why an image cannot be used.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ImageError {
    /// The buffer is shorter than `stride × (height - 1) + width`, or `stride < width`.
    #[error("a {width}×{height} image with stride {stride} needs {needed} bytes, the buffer has {len}")]
    BufferTooSmall {
        /// Width in pixels.
        width: usize,
        /// Height in pixels.
        height: usize,
        /// Row stride in bytes.
        stride: usize,
        /// Bytes needed.
        needed: usize,
        /// Bytes given.
        len: usize,
    },
    /// The image has no pixels.
    #[error("the image is empty ({width}×{height})")]
    Empty {
        /// Width in pixels.
        width: usize,
        /// Height in pixels.
        height: usize,
    },
}

impl<'a> ImageView<'a> {
    /// Wraps a row-major buffer.
    pub fn new(data: &'a [u8], width: usize, height: usize, stride: usize) -> Result<Self, ImageError> {
        if width == 0 || height == 0 {
            return Err(ImageError::Empty { width, height });
        }
        let needed = stride.saturating_mul(height - 1).saturating_add(width);
        if stride < width || data.len() < needed {
            return Err(ImageError::BufferTooSmall { width, height, stride, needed, len: data.len() });
        }
        Ok(Self { data, width, height, stride })
    }

    /// Wraps a tightly packed `width × height` buffer.
    pub fn packed(data: &'a [u8], width: usize, height: usize) -> Result<Self, ImageError> {
        Self::new(data, width, height, width)
    }

    /// Width in pixels.
    #[inline]
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height in pixels.
    #[inline]
    pub fn height(&self) -> usize {
        self.height
    }

    /// Bytes between rows.
    #[inline]
    pub fn stride(&self) -> usize {
        self.stride
    }

    /// Row `y`.
    #[inline]
    pub fn row(&self, y: usize) -> &'a [u8] {
        &self.data[y * self.stride..y * self.stride + self.width]
    }

    /// The whole buffer (rows `stride` apart).
    #[inline]
    pub fn data(&self) -> &'a [u8] {
        self.data
    }
}

/// An owned 8-bit image with a border of `border` pixels on every side, as the extractor keeps
/// its pyramid levels: the interior is the image, the border is filled by reflection.
#[derive(Clone, Debug, Default)]
pub struct PaddedImage {
    data: Vec<u8>,
    width: usize,
    height: usize,
    border: usize,
}

impl PaddedImage {
    /// Resizes the buffer for a `width × height` interior with `border` pixels around it; reuses
    /// the allocation when it is large enough.
    pub fn reshape(&mut self, width: usize, height: usize, border: usize) {
        self.width = width;
        self.height = height;
        self.border = border;
        self.data.resize((width + 2 * border) * (height + 2 * border), 0);
    }

    /// Interior width.
    #[inline]
    pub fn width(&self) -> usize {
        self.width
    }

    /// Interior height.
    #[inline]
    pub fn height(&self) -> usize {
        self.height
    }

    /// Border width on each side.
    pub fn border(&self) -> usize {
        self.border
    }

    /// Bytes between rows (interior width plus both borders).
    #[inline]
    pub fn stride(&self) -> usize {
        self.width + 2 * self.border
    }

    /// Offset in [`PaddedImage::raw`] of interior pixel `(0, 0)`.
    #[inline]
    pub fn origin(&self) -> usize {
        self.border * self.stride() + self.border
    }

    /// The whole buffer, borders included.
    #[inline]
    pub fn raw(&self) -> &[u8] {
        &self.data
    }

    /// The interior as a view.
    pub fn interior(&self) -> ImageView<'_> {
        let start = self.origin();
        let end = start + (self.height - 1) * self.stride() + self.width;
        ImageView {
            data: &self.data[start..end],
            width: self.width,
            height: self.height,
            stride: self.stride(),
        }
    }

    /// Mutable interior row `y`.
    pub fn interior_row_mut(&mut self, y: usize) -> &mut [u8] {
        let start = self.origin() + y * self.stride();
        let width = self.width;
        &mut self.data[start..start + width]
    }

    /// Fills the border by `BORDER_REFLECT_101` of the interior (`gfedcb|abcdefgh|gfedcba`).
    pub fn fill_border_reflect101(&mut self) {
        let (w, h, b, stride) = (self.width, self.height, self.border, self.stride());
        for y in 0..h {
            let row = &mut self.data[(y + b) * stride..(y + b + 1) * stride];
            if b < w {
                // One reflection each side: mirrored copies of the pixels next to the edge pixel.
                let (left, rest) = row.split_at_mut(b);
                for (l, &p) in left.iter_mut().rev().zip(&rest[1..=b]) {
                    *l = p;
                }
                let (inner, right) = row.split_at_mut(b + w);
                for (r, &p) in right.iter_mut().zip(inner[b + w - 1 - b..b + w - 1].iter().rev()) {
                    *r = p;
                }
            } else {
                for i in 0..b {
                    row[b - 1 - i] = row[b + reflect101(-(i as isize) - 1, w)];
                    row[b + w + i] = row[b + reflect101((w + i) as isize, w)];
                }
            }
        }
        for i in 0..b {
            let top_src = b + reflect101(-(i as isize) - 1, h);
            let bottom_src = b + reflect101((h + i) as isize, h);
            self.data.copy_within(top_src * stride..(top_src + 1) * stride, (b - 1 - i) * stride);
            self.data.copy_within(bottom_src * stride..(bottom_src + 1) * stride, (b + h + i) * stride);
        }
    }
}

/// OpenCV's `BORDER_REFLECT_101` index for position `i` of a line of `n` (≥ 1) pixels.
pub fn reflect101(mut i: isize, n: usize) -> usize {
    let n = n as isize;
    if n == 1 {
        return 0;
    }
    loop {
        if i < 0 {
            i = -i;
        } else if i >= n {
            i = 2 * n - 2 - i;
        } else {
            return i as usize;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reflect101_matches_opencv() {
        let line: Vec<usize> = (-4..9).map(|i| reflect101(i, 5)).collect();
        assert_eq!(line, vec![4, 3, 2, 1, 0, 1, 2, 3, 4, 3, 2, 1, 0]);
        assert_eq!(reflect101(-3, 1), 0);
    }

    #[test]
    fn padding_reflects_the_interior() {
        let mut p = PaddedImage::default();
        p.reshape(3, 2, 2);
        p.interior_row_mut(0).copy_from_slice(&[1, 2, 3]);
        p.interior_row_mut(1).copy_from_slice(&[4, 5, 6]);
        p.fill_border_reflect101();
        let rows: Vec<&[u8]> = p.raw().chunks(7).collect();
        assert_eq!(rows[2], &[3, 2, 1, 2, 3, 2, 1]);
        // Rows -2 and 2 of a 2-row image both reflect to row 0.
        assert_eq!(rows[0], rows[2]);
        assert_eq!(rows[4], rows[2]);
        assert_eq!(rows[1], &[6, 5, 4, 5, 6, 5, 4]);
        // Borders wider than the image reflect more than once (and the wide and narrow cases
        // agree with `reflect101` pixel by pixel).
        for (w, b) in [(2, 3), (5, 3), (9, 4)] {
            let mut p = PaddedImage::default();
            p.reshape(w, 3, b);
            for y in 0..3 {
                p.interior_row_mut(y).iter_mut().enumerate().for_each(|(x, v)| *v = (10 * y + x) as u8);
            }
            p.fill_border_reflect101();
            let stride = w + 2 * b;
            for (i, &v) in p.raw().iter().enumerate() {
                let (x, y) = ((i % stride) as isize - b as isize, (i / stride) as isize - b as isize);
                assert_eq!(v, (10 * reflect101(y, 3) + reflect101(x, w)) as u8, "w {w} b {b} at ({x}, {y})");
            }
        }
    }

    #[test]
    fn views_check_their_buffer() {
        assert!(ImageView::new(&[0; 10], 4, 3, 4).is_err());
        assert!(ImageView::new(&[0; 10], 4, 3, 3).is_err());
        assert!(ImageView::packed(&[], 0, 0).is_err());
        assert_eq!(ImageView::new(&[0; 10], 2, 3, 4).unwrap().row(2).len(), 2);
    }
}
