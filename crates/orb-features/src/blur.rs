//! The 7×7 Gaussian (σ = 2) applied before descriptors, bit-exact with OpenCV 4's fixed-point
//! `GaussianBlur` on 8-bit images: Q8 taps (error-diffused so they sum to 256), an exact
//! horizontal pass, a vertical pass in Q16 rounded to nearest, `BORDER_REFLECT_101`.

use crate::image::PaddedImage;

/// The Q8 taps of a 7-tap Gaussian of standard deviation `sigma` (`[18, 34, 48, 56, 48, 34, 18]`
/// for σ = 2), quantized with OpenCV's error diffusion.
pub fn gaussian_taps_q8(sigma: f64) -> [u32; 7] {
    let mut values = [0.0f64; 7];
    let scale = -0.5 / (sigma * sigma);
    let mut sum = 0.0;
    for (i, v) in values.iter_mut().enumerate() {
        let x = i as f64 - 3.0;
        *v = (x * x * scale).exp();
        sum += *v;
    }
    let mut taps = [0u32; 7];
    let mut err = 0.0;
    let mut total = 0u32;
    for i in 0..3 {
        let adjusted = values[i] / sum * 256.0 + err;
        let q = adjusted.round_ties_even();
        err = adjusted - q;
        taps[i] = q as u32;
        taps[6 - i] = q as u32;
        total += 2 * q as u32;
    }
    taps[3] = 256 - total;
    taps
}

/// The Q8 taps of ORB-SLAM2's blur (σ = 2), as constants so that the passes multiply by shifts
/// and adds ([`gaussian_taps_q8`]`(2.0)`, checked by a test).
const TAPS: [u16; 7] = [18, 34, 48, 56, 48, 34, 18];

/// Scratch of [`gaussian_blur`] and [`blur_bordered`], reused across calls.
#[derive(Clone, Debug, Default)]
pub struct BlurScratch {
    horizontal: Vec<u16>,
    bordered: PaddedImage,
}

/// Blurs a tightly packed `width × height` image into `dst` (same size): [`blur_bordered`] on a
/// copy with a 3-pixel `BORDER_REFLECT_101` border.
pub fn gaussian_blur(src: &[u8], width: usize, height: usize, dst: &mut [u8], scratch: &mut BlurScratch) {
    let mut bordered = std::mem::take(&mut scratch.bordered);
    bordered.reshape(width, height, 3);
    for y in 0..height {
        bordered.interior_row_mut(y).copy_from_slice(&src[y * width..(y + 1) * width]);
    }
    bordered.fill_border_reflect101();
    blur_bordered(&bordered, dst, scratch);
    scratch.bordered = bordered;
}

/// Blurs the interior of `image` into `dst` (tightly packed, the interior's size), reading the
/// image's border (at least 3 pixels, reflected as `BORDER_REFLECT_101` — what
/// [`PaddedImage::fill_border_reflect101`] writes, and what every pyramid level has) as the
/// filter's border, so that neither the rows nor the image are copied first.
pub fn blur_bordered(image: &PaddedImage, dst: &mut [u8], scratch: &mut BlurScratch) {
    let (width, height) = (image.width(), image.height());
    assert!(image.border() >= 3 && dst.len() >= width * height, "blur_bordered needs a 3-pixel border");
    // Seven rows of horizontal sums, reused as a ring: every entry is written before it is read.
    let ring = &mut scratch.horizontal;
    ring.resize(7 * width, 0);
    blur_passes(image.raw(), image.stride(), image.origin(), width, height, ring, dst);
}

crate::simd::multiversion! {
/// The two passes of [`blur_bordered`] on rows `stride` apart with the interior's first pixel at
/// `origin`, one output row at a time: the exact horizontal sums (`u16`) of source rows `y − 3 ..=
/// y + 3` — border rows included, which are the reflected ones — kept in a ring of 7 rows, then
/// their vertical sum rounded into `dst`.
fn blur_passes(src: &[u8], stride: usize, origin: usize, width: usize, height: usize, ring: &mut [u16], dst: &mut [u8]) {
    // Source row `v` (−3 ≤ v < height + 3) into ring slot `(v + 3) % 7`. Functions, not
    // closures, so that they are inlined into (and compiled for) the kernel's AVX2 copy.
    #[inline(always)]
    fn horizontal(src: &[u8], start: usize, out: &mut [u16]) {
        let taps = TAPS;
        let p = &src[start..start + out.len() + 6];
        for x in 0..out.len() {
            // At most 255 · 256: fits u16. The taps are symmetric: four products, not seven.
            let pair = |a: usize, b: usize| u16::from(p[x + a]) + u16::from(p[x + b]);
            out[x] = taps[0] * pair(0, 6) + taps[1] * pair(1, 5) + taps[2] * pair(2, 4) + taps[3] * u16::from(p[x + 3]);
        }
    }
    #[inline(always)]
    fn slot(ring: &[u16], width: usize, k: usize) -> &[u16] {
        &ring[(k % 7) * width..(k % 7 + 1) * width]
    }
    let row_start = |v: isize| (origin as isize + v * stride as isize) as usize - 3;
    for v in -3..3isize {
        let k = (v + 3) as usize;
        horizontal(src, row_start(v), &mut ring[k * width..(k + 1) * width]);
    }
    let taps = TAPS.map(u32::from);
    for y in 0..height {
        let k = (y + 6) % 7;
        horizontal(src, row_start(y as isize + 3), &mut ring[k * width..(k + 1) * width]);
        // Rows y − 3 ..= y + 3 are slots y, y + 1, …, y + 6 (mod 7).
        let r = [
            slot(ring, width, y),
            slot(ring, width, y + 1),
            slot(ring, width, y + 2),
            slot(ring, width, y + 3),
            slot(ring, width, y + 4),
            slot(ring, width, y + 5),
            slot(ring, width, y + 6),
        ];
        let out = &mut dst[y * width..(y + 1) * width];
        for x in 0..width {
            // The taps are symmetric: four products instead of seven.
            let pair = |a: usize, b: usize| u32::from(r[a][x]) + u32::from(r[b][x]);
            let sum = taps[0] * pair(0, 6) + taps[1] * pair(1, 5) + taps[2] * pair(2, 4) + taps[3] * u32::from(r[3][x]);
            out[x] = ((sum + (1 << 15)) >> 16).min(255) as u8;
        }
    }
}
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn taps_sum_to_one() {
        assert_eq!(gaussian_taps_q8(2.0), [18, 34, 48, 56, 48, 34, 18]);
        assert_eq!(gaussian_taps_q8(2.0).map(|t| t as u16), TAPS);
    }

    #[test]
    fn flat_stays_flat_and_an_impulse_spreads() {
        let (w, h) = (16, 12);
        let mut scratch = BlurScratch::default();
        let flat = vec![77u8; w * h];
        let mut out = vec![0u8; w * h];
        gaussian_blur(&flat, w, h, &mut out, &mut scratch);
        assert!(out.iter().all(|&v| v == 77));
        let mut impulse = vec![0u8; w * h];
        impulse[6 * w + 8] = 255;
        gaussian_blur(&impulse, w, h, &mut out, &mut scratch);
        // 255 · 56 · 56 / 65536 = 12.2
        assert_eq!(out[6 * w + 8], 12);
        assert_eq!(out[6 * w + 5], ((255 * 18 * 56 + (1 << 15)) >> 16) as u8);
    }
}
