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

/// OpenCV's `cornerScore<16>`: `max(t, strongest darker arc, strongest brighter arc) − 1`, where
/// an arc's strength is the smallest contrast over its 9 contiguous circle pixels. Computed by
/// doubling sliding minima over the circle unrolled twice, which the compiler vectorizes.
fn corner_score(ring_d: &[i16; 16], threshold: i32) -> u8 {
    fn strongest_arc(d: &[i16; 32]) -> i16 {
        let mut m2 = [0i16; 31];
        for k in 0..31 {
            m2[k] = d[k].min(d[k + 1]);
        }
        let mut m4 = [0i16; 29];
        for k in 0..29 {
            m4[k] = m2[k].min(m2[k + 2]);
        }
        let mut best = i16::MIN;
        for k in 0..16 {
            best = best.max(m4[k].min(m4[k + 4]).min(d[k + 8]));
        }
        best
    }
    let mut darker = [0i16; 32];
    let mut brighter = [0i16; 32];
    for k in 0..32 {
        darker[k] = ring_d[k % 16];
        brighter[k] = -ring_d[k % 16];
    }
    let best = i32::from(strongest_arc(&darker)).max(i32::from(strongest_arc(&brighter))).max(threshold);
    (best - 1) as u8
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

/// Scores pixels `[3, 3 + n)` of the row starting at `row_start` (an index into `data`): writes
/// each corner's score to `scores[j]` and pushes `j`; leaves the other entries alone.
#[allow(clippy::too_many_arguments)]
fn score_row(
    data: &[u8],
    row_start: usize,
    n: usize,
    offsets: &[isize; 16],
    threshold: u8,
    scratch: &mut FastScratch,
    scores: &mut [u8],
    positions: &mut Vec<u16>,
) {
    let t = i32::from(threshold);
    scratch.quick.resize(n, 0);
    quick_test(data, row_start + 3, n, offsets, threshold, scratch);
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
        if (d & 1 != 0 && has_arc_of_nine(darker)) || (d & 2 != 0 && has_arc_of_nine(brighter)) {
            let diffs: [i16; 16] = std::array::from_fn(|k| (v - ring[k]) as i16);
            scores[j] = corner_score(&diffs, t);
            positions.push(j as u16);
        }
    }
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
    let mut scores = std::mem::take(&mut scratch.scores);
    let mut positions = std::mem::take(&mut scratch.positions);
    for k in 0..3 {
        scores[k].clear();
        scores[k].resize(w, 0);
        positions[k].clear();
    }
    // Row i's scores live in slot i % 3; a row's maxima are decided when row i + 1 is scored.
    for i in 3..h - 2 {
        let slot = i % 3;
        scores[slot].fill(0);
        positions[slot].clear();
        if i < h - 3 {
            score_row(
                data,
                i * image.stride(),
                w - 6,
                &offsets,
                threshold,
                scratch,
                &mut scores[slot],
                &mut positions[slot],
            );
        }
        if i == 3 {
            continue;
        }
        let (prev, pprev, curr) = ((i - 1) % 3, (i + 1) % 3, slot);
        for &j in &positions[prev] {
            let j = j as usize;
            let (p, pp, c) = (&scores[prev], &scores[pprev], &scores[curr]);
            let s = p[j];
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
    scratch.scores = scores;
    scratch.positions = positions;
}

/// The FAST score of every pixel of `image` at `threshold` (0 where it is no corner), row-major
/// with the image's width, before non-maximum suppression. Scoring a whole level once and then
/// reading cells out of it with [`window_corners`] gives what FAST on each cell gives, without
/// scoring the cells' overlaps twice.
pub fn score_map(image: ImageView<'_>, threshold: u8, map: &mut Vec<u8>, scratch: &mut FastScratch) {
    let (w, h) = (image.width(), image.height());
    map.clear();
    map.resize(w * h, 0);
    if w < 7 || h < 7 {
        return;
    }
    let offsets: [isize; 16] = CIRCLE.map(|(dx, dy)| dx + dy * image.stride() as isize);
    let mut positions = std::mem::take(&mut scratch.positions[0]);
    for i in 3..h - 3 {
        positions.clear();
        let row = &mut map[i * w..(i + 1) * w];
        score_row(image.data(), i * image.stride(), w - 6, &offsets, threshold, scratch, row, &mut positions);
    }
    scratch.positions[0] = positions;
}

/// The corners `cv::FAST` finds at `threshold` on the sub-image `x0..x1 × y0..y1` of an image whose
/// [`score_map`] (made at a threshold ≤ `threshold`, width `width`) is `map`: scores inside the
/// sub-image's own detection area `[3, w−3) × [3, h−3)`, non-max suppressed against neighbours in
/// that area only. Positions are relative to `(x0, y0)`; order is row-major.
pub fn window_corners(
    map: &[u8],
    width: usize,
    (x0, y0, x1, y1): (usize, usize, usize, usize),
    threshold: u8,
    out: &mut Vec<Corner>,
) {
    if x1 < x0 + 7 || y1 < y0 + 7 {
        return;
    }
    let (left, right, top, bottom) = (x0 + 3, x1 - 3, y0 + 3, y1 - 3);
    let score = |x: usize, y: usize| -> u8 {
        if x < left || x >= right || y < top || y >= bottom {
            return 0;
        }
        let s = map[y * width + x];
        if s >= threshold { s } else { 0 }
    };
    for y in top..bottom {
        let row = &map[y * width..];
        let mut x = left;
        while x < right {
            // Most of a score map is zero: skip it eight bytes at a time.
            if x + 8 <= right && u64::from_le_bytes(row[x..x + 8].try_into().unwrap_or([1; 8])) == 0 {
                x += 8;
                continue;
            }
            let s = row[x];
            x += 1;
            if s < threshold || s == 0 {
                continue;
            }
            let x = x - 1;
            let neighbours = [
                score(x - 1, y - 1),
                score(x, y - 1),
                score(x + 1, y - 1),
                score(x - 1, y),
                score(x + 1, y),
                score(x - 1, y + 1),
                score(x, y + 1),
                score(x + 1, y + 1),
            ];
            if neighbours.iter().all(|&n| s > n) {
                out.push(Corner { x: (x - x0) as u16, y: (y - y0) as u16, score: s });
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
    fn windows_of_a_score_map_equal_fast_on_the_window() {
        let (w, h) = (96, 64);
        let data: Vec<u8> = (0..w * h)
            .map(|i: usize| {
                let (x, y) = (i % w, i / w);
                (((x / 3) * 131 + (y / 4) * 71).wrapping_mul(2654435761usize) >> 11) as u8
                    ^ (((i * 40503) >> 7) as u8 & 31)
            })
            .collect();
        let image = ImageView::packed(&data, w, h).unwrap();
        let mut scratch = FastScratch::default();
        let mut map = Vec::new();
        score_map(image, 7, &mut map, &mut scratch);
        for (x0, y0, x1, y1) in [(0, 0, 36, 36), (30, 20, 66, 56), (50, 10, 96, 40), (10, 40, 40, 64)] {
            for t in [7u8, 20] {
                let cell = ImageView::new(&data[y0 * w + x0..], x1 - x0, y1 - y0, w).unwrap();
                let mut want = Vec::new();
                detect(cell, t, &mut want, &mut scratch);
                let mut got = Vec::new();
                window_corners(&map, w, (x0, y0, x1, y1), t, &mut got);
                assert_eq!(got, want, "window {:?} threshold {t}", (x0, y0, x1, y1));
            }
        }
    }

    #[test]
    fn score_is_the_largest_passing_threshold_minus_one() {
        // Centre 100, nine contiguous pixels at 160, the rest at 100: a bright arc of contrast 60.
        let mut d = [0i16; 16];
        d[..9].fill(-60);
        assert_eq!(corner_score(&d, 20), 59);
        // Eight are not an arc: the score falls back to the threshold.
        d[8] = 0;
        assert_eq!(corner_score(&d, 20), 19);
        // A darker arc wraps around the end of the circle.
        let mut w = [0i16; 16];
        for k in [12, 13, 14, 15, 0, 1, 2, 3, 4] {
            w[k] = 45 + k as i16;
        }
        assert_eq!(corner_score(&w, 7), 44);
    }
}
