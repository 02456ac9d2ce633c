//! The image pyramid: each level resized from the previous one with OpenCV's fixed-point bilinear
//! interpolation, then padded by reflection, exactly as ORB-SLAM2 builds it.

use crate::image::{ImageView, PaddedImage};

/// Border added around every level, pixels (ORB-SLAM2's `EDGE_THRESHOLD`).
pub const EDGE_THRESHOLD: usize = 19;

const COEF_BITS: i32 = 11;
const COEF_SCALE: f32 = (1 << COEF_BITS) as f32;

/// Per destination coordinate of a resize: the first source index and the 11-bit fixed-point
/// weights of it and of the next one (sum ≈ 2048).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Tap {
    /// First source pixel (the second is `index + 1`, clipped to the line).
    pub index: usize,
    /// Weight of `index`.
    pub w0: i32,
    /// Weight of `index + 1`.
    pub w1: i32,
}

/// OpenCV's `saturate_cast<short>(float)`: round half to even (weights are within `[0, 2048]`;
/// by the float adder, not a `rintf` call, on the baseline target).
fn round_i32(v: f32) -> i32 {
    crate::descriptor::round_even(v)
}

/// The taps of one axis of [`resize_linear`] from `src` to `dst` pixels: `fx = (float)((d + 0.5) ·
/// scale − 0.5)` with `scale = 1 / (dst / src)` in double. `cv::resize` zeroes the fraction past
/// the ends along x (`clamp_fraction`) but along y only clips the row indices, keeping both weights.
pub fn taps(src: usize, dst: usize, clamp_fraction: bool, out: &mut Vec<Tap>) {
    out.clear();
    let scale = 1.0 / (dst as f64 / src as f64);
    for d in 0..dst {
        let f = ((d as f64 + 0.5) * scale - 0.5) as f32;
        // `floor` without a libm call on the baseline target (exact for |f| < 2²³).
        let truncated = f as i64;
        let mut s = if (truncated as f32) > f { truncated - 1 } else { truncated };
        let mut frac = f - s as f32;
        if s < 0 {
            s = 0;
            if clamp_fraction {
                frac = 0.0;
            }
        }
        if s >= src as i64 - 1 {
            s = src as i64 - 1;
            if clamp_fraction {
                frac = 0.0;
            }
        }
        out.push(Tap {
            index: s as usize,
            w0: round_i32((1.0 - frac) * COEF_SCALE),
            w1: round_i32(frac * COEF_SCALE),
        });
    }
}

/// Scratch buffers of [`resize_linear`], reused across calls.
#[derive(Clone, Debug, Default)]
pub struct ResizeScratch {
    x_taps: Vec<Tap>,
    y_taps: Vec<Tap>,
    octets: Vec<Octet>,
    rows: [Vec<i16>; 2],
    row_index: [usize; 2],
}

/// Bilinear resize of `src` into the interior of `dst` (already shaped), bit-exact with OpenCV's
/// `cv::resize(..., INTER_LINEAR)` on 8-bit images: 11-bit weights, horizontal sums in `i32`,
/// vertical combination `((b0·(S0>>4))>>16 + (b1·(S1>>4))>>16 + 2) >> 2`.
pub fn resize_linear(src: ImageView<'_>, dst: &mut PaddedImage, scratch: &mut ResizeScratch) {
    let (sw, sh) = (src.width(), src.height());
    let (dw, dh) = (dst.width(), dst.height());
    taps(sw, dw, true, &mut scratch.x_taps);
    taps(sh, dh, false, &mut scratch.y_taps);
    Octet::cover(&scratch.x_taps, sw, &mut scratch.octets);
    for r in &mut scratch.rows {
        r.resize(dw, 0);
    }
    scratch.row_index = [usize::MAX, usize::MAX];
    for y in 0..dh {
        let t = scratch.y_taps[y];
        let sy = [t.index, (t.index + 1).min(sh - 1)];
        // Consecutive output rows share source rows: keep the two last resized ones.
        if scratch.row_index[1] == sy[0] && scratch.row_index[0] != sy[0] {
            scratch.rows.swap(0, 1);
            scratch.row_index.swap(0, 1);
        }
        for (k, &row) in sy.iter().enumerate() {
            if scratch.row_index[k] != row {
                resize_row(src.row(row), &mut scratch.rows[k], &scratch.x_taps, &scratch.octets);
                scratch.row_index[k] = row;
            }
        }
        let [r0, r1] = &scratch.rows;
        blend_rows(r0, r1, t.w0 as i16, t.w1 as i16, dst.interior_row_mut(y));
    }
}

/// Eight consecutive outputs of the horizontal pass whose source pixels lie in the 16 bytes of
/// the row from `base`: which bytes (as `i16` pairs `(a, b)`, 0x80 = zero byte; the first four
/// outputs' in the low 16 bytes, the last four's in the high 16) and their weights, so that one
/// byte shuffle of the window (in both halves of an AVX2 register) and one multiply-add of pairs
/// give the eight sums.
#[derive(Clone, Copy, Debug, Default)]
struct Octet {
    base: usize,
    shuffle: [u64; 4],
    weights: [u64; 4],
}

impl Octet {
    /// The octets of the first outputs of a row of `src_width` pixels, up to the first eight
    /// whose pixels do not fit 16 bytes of the row (a large scale factor, or the row's end); the
    /// outputs after them take the one-by-one path.
    fn cover(x_taps: &[Tap], src_width: usize, out: &mut Vec<Self>) {
        out.clear();
        let last = src_width.saturating_sub(1);
        for eight in x_taps.chunks_exact(8) {
            let base = eight[0].index;
            let second = |t: &Tap| (t.index + 1).min(last);
            if base + 16 > src_width || second(&eight[7]) >= base + 16 {
                break;
            }
            let (mut shuffle, mut weights) = ([0x80u8; 32], [0i16; 16]);
            for (k, t) in eight.iter().enumerate() {
                shuffle[4 * k] = (t.index - base) as u8;
                shuffle[4 * k + 2] = (second(t) - base) as u8;
                weights[2 * k] = t.w0 as i16;
                weights[2 * k + 1] = t.w1 as i16;
            }
            let bytes = |b: &[u8]| u64::from_le_bytes(b.try_into().unwrap_or([0; 8]));
            let lanes = |w: &[i16]| w.iter().rev().fold(0u64, |acc, &v| (acc << 16) | u64::from(v as u16));
            out.push(Self {
                base,
                shuffle: std::array::from_fn(|i| bytes(&shuffle[8 * i..8 * i + 8])),
                weights: std::array::from_fn(|i| lanes(&weights[4 * i..4 * i + 4])),
            });
        }
    }
}

crate::simd::multiversion! {
/// The horizontal pass of one row: `out[x] = (row[i]·w0 + row[i+1]·w1) >> 4` for each tap (the
/// `>> 4` of OpenCV's vertical pass, done here so that the row fits `i16`: at most 255·2048 >> 4
/// = 32640). Past the right end the second weight is 0 (`clamp_fraction`), so the clipped
/// neighbour adds nothing: one branch-free form for every tap.
fn resize_row(row: &[u8], out: &mut [i16], x_taps: &[Tap], octets: &[Octet]) {
    let _ = octets;
    resize_taps(row, out, x_taps);
}
avx2 {
    // Eight outputs per octet: its 16 bytes of the row in both halves of a register, their pixel
    // pairs shuffled out, each pair multiply-added with its weights (exact: 255·2048·2 fits
    // `i32`), shifted, narrowed.
    use std::arch::x86_64::{
        _mm256_extract_epi64, _mm256_madd_epi16, _mm256_packs_epi32, _mm256_set_epi64x, _mm256_shuffle_epi8,
        _mm256_srai_epi32,
    };
    let word = |b: &[u8]| i64::from_le_bytes(b.try_into().unwrap_or([0; 8]));
    let vector = |v: &[u64; 4]| _mm256_set_epi64x(v[3] as i64, v[2] as i64, v[1] as i64, v[0] as i64);
    let mut done = 0;
    for (q, o) in octets.iter().zip(out.chunks_exact_mut(8)) {
        let Some(window) = row.get(q.base..q.base + 16) else { break };
        done += 8;
        let (low, high) = (word(&window[..8]), word(&window[8..]));
        let pixels = _mm256_set_epi64x(high, low, high, low);
        let sums = _mm256_srai_epi32(_mm256_madd_epi16(_mm256_shuffle_epi8(pixels, vector(&q.shuffle)), vector(&q.weights)), 4);
        // Per half: its four sums twice; the first copy of each.
        let packed = _mm256_packs_epi32(sums, sums);
        let eight = [_mm256_extract_epi64::<0>(packed) as u64, _mm256_extract_epi64::<2>(packed) as u64];
        for (k, o) in o.iter_mut().enumerate() {
            *o = (eight[k / 4] >> (16 * (k % 4))) as i16;
        }
    }
    resize_taps(row, &mut out[done..], &x_taps[done.min(x_taps.len())..]);
}
}

/// The horizontal pass one tap at a time.
#[inline(always)]
fn resize_taps(row: &[u8], out: &mut [i16], x_taps: &[Tap]) {
    let last = row.len() - 1;
    for (o, t) in out.iter_mut().zip(x_taps) {
        let a = i32::from(row[t.index]);
        let b = i32::from(row[(t.index + 1).min(last)]);
        *o = ((a * t.w0 + b * t.w1) >> 4) as i16;
    }
}

crate::simd::multiversion! {
/// The vertical pass: `((b0·r0) >> 16 + (b1·r1) >> 16 + 2) >> 2`, saturated to 8 bits. Each
/// product's high half is one 16-bit multiply-high per lane.
fn blend_rows(r0: &[i16], r1: &[i16], b0: i16, b1: i16, out: &mut [u8]) {
    let n = out.len().min(r0.len()).min(r1.len());
    let (r0, r1, out) = (&r0[..n], &r1[..n], &mut out[..n]);
    for x in 0..n {
        let high = |r: i16, b: i16| ((i32::from(r) * i32::from(b)) >> 16) as i16;
        let v = high(r0[x], b0) + high(r1[x], b1) + 2;
        out[x] = (v >> 2).clamp(0, 255) as u8;
    }
}
}

/// Size of the level at `scale` of a `width × height` image, rounded as ORB-SLAM2 rounds it
/// (`cvRound(width / scale)` in float), at least 1×1.
pub fn level_size(width: usize, height: usize, scale: f32) -> (usize, usize) {
    let inv = 1.0 / scale;
    let w = (width as f32 * inv).round_ties_even() as usize;
    let h = (height as f32 * inv).round_ties_even() as usize;
    (w.max(1), h.max(1))
}

/// The pyramid of one image: `levels[l]` holds level `l` with a [`EDGE_THRESHOLD`] border.
#[derive(Clone, Debug, Default)]
pub struct Pyramid {
    levels: Vec<PaddedImage>,
    scratch: ResizeScratch,
}

impl Pyramid {
    /// Rebuilds the pyramid of `image` for `scales` (level `l` is `image / scales[l]`, rounded as
    /// ORB-SLAM2 rounds it), reusing every buffer.
    pub fn build(&mut self, image: ImageView<'_>, scales: &[f32]) {
        self.levels.resize_with(scales.len(), PaddedImage::default);
        for (level, &scale) in scales.iter().enumerate() {
            let (w, h) = level_size(image.width(), image.height(), scale);
            let (done, rest) = self.levels.split_at_mut(level);
            let current = &mut rest[0];
            current.reshape(w, h, EDGE_THRESHOLD);
            if level == 0 {
                for y in 0..image.height() {
                    current.interior_row_mut(y).copy_from_slice(image.row(y));
                }
            } else {
                resize_linear(done[level - 1].interior(), current, &mut self.scratch);
            }
            current.fill_border_reflect101();
        }
    }

    /// The levels, finest first.
    pub fn levels(&self) -> &[PaddedImage] {
        &self.levels
    }

    /// The levels' interiors (no border), finest first.
    pub fn views(&self) -> Vec<ImageView<'_>> {
        self.levels.iter().map(PaddedImage::interior).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kitti_level_sizes() {
        let data = vec![7u8; 1241 * 376];
        let image = ImageView::packed(&data, 1241, 376).unwrap();
        let mut pyramid = Pyramid::default();
        let scales: Vec<f32> = (0..8).map(|l| 1.2f32.powi(l)).collect();
        pyramid.build(image, &scales);
        let sizes: Vec<(usize, usize)> = pyramid.levels().iter().map(|l| (l.width(), l.height())).collect();
        assert_eq!(sizes[1], (1034, 313));
        assert_eq!(sizes[7], (346, 105));
        assert!(pyramid.levels()[3].raw().iter().all(|&v| v == 7), "a flat image stays flat");
    }

    #[test]
    fn resize_of_a_ramp_interpolates() {
        let data: Vec<u8> = (0..12).map(|x| (x * 20) as u8).collect();
        let image = ImageView::packed(&data, 12, 1).unwrap();
        let mut dst = PaddedImage::default();
        dst.reshape(10, 1, 0);
        resize_linear(image, &mut dst, &mut ResizeScratch::default());
        // fx = (x + 0.5) · 1.2 − 0.5 → value 20 · fx, clamped at the ends.
        let got = dst.interior().row(0).to_vec();
        let want: Vec<u8> =
            (0..10).map(|x| (20.0 * ((x as f32 + 0.5) * 1.2 - 0.5).clamp(0.0, 11.0)).round() as u8).collect();
        for (g, w) in got.iter().zip(&want) {
            assert!((*g as i32 - *w as i32).abs() <= 1, "{got:?} vs {want:?}");
        }
    }
}
