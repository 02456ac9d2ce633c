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

/// The strongest arc of one polarity: the largest, over the 16 arcs of 9 contiguous circle
/// pixels, of the smallest contrast on the arc (`v − p` for darker pixels, `p − v` for brighter
/// ones; `ring_d` holds `v − p`). Doubling sliding minima over the circle unrolled twice, which
/// the compiler vectorizes.
fn strongest_arc(ring_d: &[i16; 16], darker: bool) -> i16 {
    let d: [i16; 32] = std::array::from_fn(|k| if darker { ring_d[k % 16] } else { -ring_d[k % 16] });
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

/// OpenCV's `cornerScore<16>`: `max(t, strongest darker arc, strongest brighter arc) − 1`.
#[cfg(test)]
fn corner_score(ring_d: &[i16; 16], threshold: i32) -> u8 {
    let best = i32::from(strongest_arc(ring_d, true)).max(i32::from(strongest_arc(ring_d, false)));
    (best.max(threshold) - 1) as u8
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

/// Pixels per chunk of the segment test: one 128-bit vector of bytes.
const CHUNK: usize = 16;

/// Per lane of a 16-bit mask over the 16 circle positions, whether 9 circularly contiguous
/// positions are all set: runs of 2, 4, 8, then 9 by doubling. `m[k]` holds bit `j` for centre
/// `j` of a chunk; the result has bit `j` set where centre `j` passes.
fn arc_of_nine_lanes(m: &[u32; 16]) -> u32 {
    let mut runs2 = [0u32; 16];
    for k in 0..16 {
        runs2[k] = m[k] & m[(k + 1) & 15];
    }
    let mut runs4 = [0u32; 16];
    for k in 0..16 {
        runs4[k] = runs2[k] & runs2[(k + 2) & 15];
    }
    let mut any = 0u32;
    for k in 0..16 {
        any |= runs4[k] & runs4[(k + 4) & 15] & m[(k + 8) & 15];
    }
    any
}

/// FAST's segment test for the 16 centres starting at `data[centre]`: bit `j` of the first mask
/// is set where 9 contiguous circle pixels of centre `j` are all darker than `v − t`, of the
/// second where they are all brighter than `v + t`. `None` if the circle leaves `data`.
fn segment_masks(data: &[u8], centre: usize, offsets: &[isize; 16], threshold: u8) -> Option<(u32, u32)> {
    let (mut darker, mut brighter) = ([0u32; 16], [0u32; 16]);
    let c = data.get(centre..)?.first_chunk::<CHUNK>()?;
    let compare = |k: usize| -> Option<(u32, u32)> {
        let ring = data.get(centre.checked_add_signed(offsets[k])?..)?.first_chunk::<CHUNK>()?;
        Some(simd::compare(ring, c, threshold))
    };
    // OpenCV's quick rejection: a run of 9 holds one of positions k and k + 8, for every k; test
    // k = 0 and 4 first and skip the chunk when no centre can pass.
    for k in [0, 8, 4, 12] {
        (darker[k], brighter[k]) = compare(k)?;
    }
    let maybe = |m: &[u32; 16]| (m[0] | m[8]) & (m[4] | m[12]);
    if maybe(&darker) | maybe(&brighter) == 0 {
        return Some((0, 0));
    }
    for k in [1, 2, 3, 5, 6, 7, 9, 10, 11, 13, 14, 15] {
        (darker[k], brighter[k]) = compare(k)?;
    }
    Some((arc_of_nine_lanes(&darker), arc_of_nine_lanes(&brighter)))
}

/// The per-lane comparisons of the segment test: bit `j` of the first mask where
/// `ring[j] < centre[j] − t`, of the second where `ring[j] > centre[j] + t` (saturating, which is
/// exact: no pixel is below 0 or above 255).
#[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
mod simd {
    use std::arch::x86_64::{
        __m128i, _mm_adds_epu8, _mm_cmpeq_epi8, _mm_max_epu8, _mm_min_epu8, _mm_movemask_epi8,
        _mm_set_epi64x, _mm_set1_epi8, _mm_subs_epu8,
    };

    #[target_feature(enable = "sse2")]
    fn load(bytes: &[u8; 16]) -> __m128i {
        let (lo, hi) = bytes.split_at(8);
        let word = |half: &[u8]| i64::from_le_bytes(half.try_into().unwrap_or([0; 8]));
        _mm_set_epi64x(word(hi), word(lo))
    }

    #[target_feature(enable = "sse2")]
    fn compare_sse2(ring: &[u8; 16], centre: &[u8; 16], threshold: u8) -> (u32, u32) {
        let (r, c, t) = (load(ring), load(centre), _mm_set1_epi8(threshold as i8));
        let (lo, hi) = (_mm_subs_epu8(c, t), _mm_adds_epu8(c, t));
        // r ≥ lo ⇔ max(r, lo) = r; r ≤ hi ⇔ min(r, hi) = r.
        let not_darker = _mm_movemask_epi8(_mm_cmpeq_epi8(_mm_max_epu8(r, lo), r)) as u32;
        let not_brighter = _mm_movemask_epi8(_mm_cmpeq_epi8(_mm_min_epu8(r, hi), r)) as u32;
        (!not_darker & 0xFFFF, !not_brighter & 0xFFFF)
    }

    pub(super) fn compare(ring: &[u8; 16], centre: &[u8; 16], threshold: u8) -> (u32, u32) {
        // SAFETY: `compare_sse2` only needs SSE2, which this build enables for the whole target
        // (the `cfg` on the module), so every CPU that runs the binary has it. It touches memory
        // only through the two array references.
        #[allow(unsafe_code)]
        unsafe {
            compare_sse2(ring, centre, threshold)
        }
    }
}

/// The portable comparisons (targets without SSE2): the same masks, lane by lane.
#[cfg(not(all(target_arch = "x86_64", target_feature = "sse2")))]
mod simd {
    pub(super) fn compare(ring: &[u8; 16], centre: &[u8; 16], threshold: u8) -> (u32, u32) {
        let (mut darker, mut brighter) = (0u32, 0u32);
        for j in 0..16 {
            darker |= u32::from(ring[j] < centre[j].saturating_sub(threshold)) << j;
            brighter |= u32::from(ring[j] > centre[j].saturating_add(threshold)) << j;
        }
        (darker, brighter)
    }
}

/// The score of the corner at `data[centre]` whose arc of 9 is `darker` (else brighter) than the
/// centre: OpenCV's `cornerScore<16>`, which is that arc polarity's strength minus one — the other
/// polarity has no arc above 0 (two arcs of 9 on 16 pixels share a pixel), and the strength is
/// above the threshold.
fn score_at(data: &[u8], centre: usize, offsets: &[isize; 16], darker: bool) -> u8 {
    let v = i32::from(data[centre]);
    let diffs: [i16; 16] =
        std::array::from_fn(|k| (v - i32::from(data[(centre as isize + offsets[k]) as usize])) as i16);
    (strongest_arc(&diffs, darker) - 1) as u8
}

/// Scores pixels `[3, 3 + n)` of the row starting at `row_start` (an index into `data`): writes
/// each corner's score to `scores[j]` and pushes `j` (in increasing order); leaves the other
/// entries alone. Whole 16-pixel chunks that the quick test rejects are skipped; the others get
/// the full segment test of [`segment_masks`]; the last, partial chunk goes pixel by pixel.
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
    if n < CHUNK {
        scratch.quick.resize(n, 0);
        quick_test(data, row_start + 3, n, offsets, threshold, scratch);
        // Too narrow for one chunk: pixel by pixel.
        for jj in 0..n {
            let d = scratch.quick[jj];
            if d == 0 {
                continue;
            }
            let j = jj + 3;
            let centre = row_start + j;
            let v = i32::from(data[centre]);
            // Bit k set where circle pixel k is darker (brighter) than the centre by more than t.
            let (mut darker, mut brighter) = (0u32, 0u32);
            for (k, &offset) in offsets.iter().enumerate() {
                let p = i32::from(data[(centre as isize + offset) as usize]);
                darker |= u32::from(p < v - t) << k;
                brighter |= u32::from(p > v + t) << k;
            }
            let dark = d & 1 != 0 && has_arc_of_nine(darker);
            if dark || (d & 2 != 0 && has_arc_of_nine(brighter)) {
                scores[j] = score_at(data, centre, offsets, dark);
                positions.push(j as u16);
            }
        }
        return;
    }
    // Chunks of 16 from the left; the last one ends at the row's end and overlaps the one before,
    // its lanes already done masked off.
    let mut chunk = 0;
    loop {
        let start = chunk.min(n - CHUNK);
        let fresh = u32::MAX << (chunk - start);
        if let Some((darker, brighter)) = segment_masks(data, row_start + 3 + start, offsets, threshold) {
            let mut corners = (darker | brighter) & fresh;
            while corners != 0 {
                let lane = corners.trailing_zeros();
                corners &= corners - 1;
                let j = start + lane as usize + 3;
                scores[j] = score_at(data, row_start + j, offsets, (darker >> lane) & 1 != 0);
                positions.push(j as u16);
            }
        }
        chunk += CHUNK;
        if chunk >= n {
            break;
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
    let mut consider = |x: usize, y: usize, s: u8| {
        if s < threshold {
            return;
        }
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
    };
    for y in top..bottom {
        let row = &map[y * width..(y + 1) * width];
        let mut x = left;
        // Most of a score map is zero: read it eight bytes at a time and visit the nonzero ones.
        while x + 8 <= right {
            let mut word = u64::from_le_bytes(row[x..x + 8].try_into().unwrap_or([0; 8]));
            while word != 0 {
                let byte = word.trailing_zeros() as usize / 8;
                word &= !(0xFF << (byte * 8));
                consider(x + byte, y, row[x + byte]);
            }
            x += 8;
        }
        for (x, &s) in row.iter().enumerate().take(right).skip(x) {
            if s != 0 {
                consider(x, y, s);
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
        // Blocks over the whole 0–255 range, so that `v ∓ t` saturates.
        let extremes: Vec<u8> = (0..w * h)
            .map(|i| {
                let (x, y) = (i % w, i / w);
                [0u8, 255, 3, 250, 128, 30][((((x / 5) * 31 + (y / 4) * 17) * 2654435761usize) >> 7) % 6]
            })
            .collect();
        for (name, pixels) in [("noisy blocks", &data), ("saturating blocks", &extremes)] {
            let image = ImageView::packed(pixels, w, h).unwrap();
            for t in [7u8, 20, 40] {
                let mut corners = Vec::new();
                detect(image, t, &mut corners, &mut FastScratch::default());
                let want = naive(pixels, w, h, i32::from(t));
                assert!(want.len() > 10, "{name} have corners at {t}");
                assert_eq!(corners, want, "{name}, threshold {t}");
            }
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
