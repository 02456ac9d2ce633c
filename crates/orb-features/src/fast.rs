//! FAST-9 (16-pixel circle) corner detection with non-maximum suppression, bit-exact with OpenCV's
//! `cv::FAST(image, keypoints, threshold, true)`: same tests, same corner score, same output order
//! (row by row, left to right).

use crate::image::ImageView;

/// A FAST corner: pixel position inside the image it was detected in, and its score.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Corner {
    /// Column, pixels.
    pub x: u16,
    /// Row, pixels.
    pub y: u16,
    /// The largest threshold for which it is still a corner (OpenCV's `response`).
    pub score: u8,
}

/// Circle offsets `(dx, dy)` in OpenCV's order.
const CIRCLE: [(isize, isize); 16] = [
    (0, 3),
    (1, 3),
    (2, 2),
    (3, 1),
    (3, 0),
    (3, -1),
    (2, -2),
    (1, -3),
    (0, -3),
    (-1, -3),
    (-2, -2),
    (-3, -1),
    (-3, 0),
    (-3, 1),
    (-2, 2),
    (-1, 3),
];

/// Scratch rows of [`detect`], reused across calls.
#[derive(Clone, Debug, Default)]
pub struct FastScratch {
    scores: [Vec<u8>; 3],
    positions: [Vec<u16>; 3],
    /// Per pixel of a row: OpenCV's quick-test bits (1 darker, 2 brighter; 0 rejects).
    quick: Vec<u8>,
    /// Per pixel of a row: `v − t` and `v + t`, saturated.
    lo: Vec<u8>,
    hi: Vec<u8>,
}

/// OpenCV's quick test for a whole row at once: for each centre, the AND over the four opposite
/// pairs `(k, k+8)` of "either is darker / brighter", in bits 1 and 2. Written as plain loops over
/// byte slices so that the compiler vectorizes it. Saturating `v ∓ t` is exact: a pixel can never
/// be below 0 or above 255.
fn quick_test(
    data: &[u8],
    start: usize,
    n: usize,
    offsets: &[isize; 16],
    threshold: u8,
    scratch: &mut FastScratch,
) {
    let centre = &data[start..start + n];
    let ring = |k: usize| {
        let s = (start as isize + offsets[k]) as usize;
        &data[s..s + n]
    };
    scratch.lo.clear();
    scratch.lo.extend(centre.iter().map(|&v| v.saturating_sub(threshold)));
    scratch.hi.clear();
    scratch.hi.extend(centre.iter().map(|&v| v.saturating_add(threshold)));
    let (lo, hi, out) = (&scratch.lo[..n], &scratch.hi[..n], &mut scratch.quick[..n]);
    out.fill(3);
    for pair in [[0, 8], [2, 10], [4, 12], [6, 14], [1, 9], [3, 11], [5, 13], [7, 15]] {
        let (a, b) = (ring(pair[0]), ring(pair[1]));
        for j in 0..n {
            let darker = u8::from(a[j] < lo[j]) | u8::from(b[j] < lo[j]);
            let brighter = u8::from(a[j] > hi[j]) | u8::from(b[j] > hi[j]);
            out[j] &= darker | (brighter << 1);
        }
    }
}

/// OpenCV's `cornerScore<16>`: the largest `t` such that 9 contiguous circle pixels are all
/// brighter than `v + t` or all darker than `v − t`, minus one.
fn corner_score(d: &[i16; 25], threshold: i32) -> u8 {
    let mut a0 = threshold;
    for k in (0..16).step_by(2) {
        let mut a = i32::from(d[k + 1].min(d[k + 2]));
        a = a.min(i32::from(d[k + 3]));
        if a <= a0 {
            continue;
        }
        for j in 4..=8 {
            a = a.min(i32::from(d[k + j]));
        }
        a0 = a0.max(a.min(i32::from(d[k])));
        a0 = a0.max(a.min(i32::from(d[k + 9])));
    }
    let mut b0 = -a0;
    for k in (0..16).step_by(2) {
        let mut b = i32::from(d[k + 1].max(d[k + 2]));
        for j in 3..=5 {
            b = b.max(i32::from(d[k + j]));
        }
        if b >= b0 {
            continue;
        }
        for j in 6..=8 {
            b = b.max(i32::from(d[k + j]));
        }
        b0 = b0.min(b.max(i32::from(d[k])));
        b0 = b0.min(b.max(i32::from(d[k + 9])));
    }
    (-b0 - 1) as u8
}

/// Whether the 16-bit circular mask has 9 consecutive set bits (OpenCV's run count over the
/// 25-long unrolled circle).
fn has_arc_of_nine(mask: u32) -> bool {
    let m = mask | (mask << 16);
    let mut run = m;
    for k in 1..9 {
        run &= m >> k;
    }
    run != 0
}

/// Detects FAST-9 corners of `image` at `threshold`, appending them to `out` (non-max suppressed
/// over 3×3, as OpenCV). Corners are searched in `[3, w−3) × [3, h−3)`.
pub fn detect(image: ImageView<'_>, threshold: u8, out: &mut Vec<Corner>, scratch: &mut FastScratch) {
    let (w, h) = (image.width(), image.height());
    if w < 7 || h < 7 {
        return;
    }
    let stride = image.stride() as isize;
    let data = image.data();
    let offsets: [isize; 16] = CIRCLE.map(|(dx, dy)| dx + dy * stride);
    let t = i32::from(threshold);
    for k in 0..3 {
        scratch.scores[k].clear();
        scratch.scores[k].resize(w, 0);
        scratch.positions[k].clear();
    }
    // Row i's scores live in slot i % 3; a row's maxima are decided when row i + 1 is scored.
    for i in 3..h - 2 {
        let slot = i % 3;
        scratch.scores[slot].iter_mut().for_each(|s| *s = 0);
        scratch.positions[slot].clear();
        if i < h - 3 {
            let row_start = i * image.stride();
            let n = w - 6;
            scratch.quick.resize(n, 0);
            quick_test(data, row_start + 3, n, &offsets, threshold, scratch);
            for jj in 0..n {
                let d = scratch.quick[jj];
                if d == 0 {
                    continue;
                }
                let j = jj + 3;
                let centre = row_start + j;
                let v = i32::from(data[centre]);
                let ring: [i32; 16] =
                    std::array::from_fn(|k| i32::from(data[(centre as isize + offsets[k]) as usize]));
                // Bit k set where circle pixel k is darker (brighter) than the centre by more than t.
                let (mut darker, mut brighter) = (0u32, 0u32);
                for (k, &p) in ring.iter().enumerate() {
                    darker |= u32::from(p < v - t) << k;
                    brighter |= u32::from(p > v + t) << k;
                }
                let found =
                    (d & 1 != 0 && has_arc_of_nine(darker)) || (d & 2 != 0 && has_arc_of_nine(brighter));
                if found {
                    let diffs: [i16; 25] = std::array::from_fn(|k| (v - ring[k % 16]) as i16);
                    scratch.scores[slot][j] = corner_score(&diffs, t);
                    scratch.positions[slot].push(j as u16);
                }
            }
        }
        if i == 3 {
            continue;
        }
        let (prev, pprev, curr) = ((i - 1) % 3, (i + 1) % 3, slot);
        for &j in &scratch.positions[prev] {
            let j = j as usize;
            let s = scratch.scores[prev][j];
            let p = &scratch.scores[prev];
            let pp = &scratch.scores[pprev];
            let c = &scratch.scores[curr];
            if s > p[j + 1]
                && s > p[j - 1]
                && s > pp[j - 1]
                && s > pp[j]
                && s > pp[j + 1]
                && s > c[j - 1]
                && s > c[j]
                && s > c[j + 1]
            {
                out.push(Corner { x: j as u16, y: (i - 1) as u16, score: s });
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Brute force: every arc of 9, the score as the strongest arc's weakest contrast minus one.
    fn naive(data: &[u8], w: usize, h: usize, t: i32) -> Vec<Corner> {
        let score_at = |x: usize, y: usize| -> Option<u8> {
            let v = i32::from(data[y * w + x]);
            let d: Vec<i32> = CIRCLE
                .iter()
                .map(|&(dx, dy)| {
                    v - i32::from(data[(y as isize + dy) as usize * w + (x as isize + dx) as usize])
                })
                .collect();
            let mut best = None::<i32>;
            for start in 0..16 {
                let arc: Vec<i32> = (0..9).map(|k| d[(start + k) % 16]).collect();
                let darker = arc.iter().copied().min().unwrap_or(0);
                let brighter = arc.iter().map(|v| -v).min().unwrap_or(0);
                for c in [darker, brighter] {
                    if c > t {
                        best = Some(best.map_or(c, |b| b.max(c)));
                    }
                }
            }
            best.map(|b| (b - 1) as u8)
        };
        let mut scores = vec![0u8; w * h];
        for y in 3..h - 3 {
            for x in 3..w - 3 {
                scores[y * w + x] = score_at(x, y).unwrap_or(0);
            }
        }
        let mut out = Vec::new();
        for y in 3..h - 3 {
            for x in 3..w - 3 {
                let s = scores[y * w + x];
                let neighbours = [(-1, -1), (0, -1), (1, -1), (-1, 0), (1, 0), (-1, 1), (0, 1), (1, 1)];
                if s > 0
                    && neighbours.iter().all(|&(dx, dy)| {
                        s > scores[(y as isize + dy) as usize * w + (x as isize + dx) as usize]
                    })
                {
                    out.push(Corner { x: x as u16, y: y as u16, score: s });
                }
            }
        }
        out
    }

    #[test]
    fn matches_a_brute_force_detector() {
        let (w, h) = (64, 48);
        // Blocks of random gray with noise: corners of many strengths.
        let data: Vec<u8> = (0..w * h)
            .map(|i| {
                let (x, y) = (i % w, i / w);
                let block = ((x / 5) * 31 + (y / 4) * 17) * 2654435761usize;
                ((block >> 7) % 200) as u8 + (((i * 2246822519usize) >> 13) % 40) as u8
            })
            .collect();
        let image = ImageView::packed(&data, w, h).unwrap();
        for t in [7u8, 20, 40] {
            let mut corners = Vec::new();
            detect(image, t, &mut corners, &mut FastScratch::default());
            let want = naive(&data, w, h, i32::from(t));
            assert!(want.len() > 10, "the test image has corners at {t}");
            assert_eq!(corners, want, "threshold {t}");
        }
        // A flat image has none.
        let flat = vec![90u8; 32 * 32];
        let mut none = Vec::new();
        detect(ImageView::packed(&flat, 32, 32).unwrap(), 5, &mut none, &mut FastScratch::default());
        assert!(none.is_empty());
    }

    #[test]
    fn score_is_the_largest_passing_threshold_minus_one() {
        // Centre 100, nine contiguous pixels at 160, the rest at 100: a bright arc of contrast 60.
        let mut d = [0i16; 25];
        d[..9].fill(-60);
        for k in 16..25 {
            d[k] = d[k - 16];
        }
        assert_eq!(corner_score(&d, 20), 59);
    }
}
