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

/// Centres per chunk of the segment test: the byte lanes of one AVX2 vector (two SSE2 ones).
const LANES: usize = 32;

/// One byte per centre of a chunk.
type Lanes = [u8; LANES];

/// `[e(0), e(1), …, e(15)]` for an expression `e` of the circle position `k`, written out: arrays
/// of lanes built by a loop stay in memory, array literals with constant indices stay in
/// registers.
macro_rules! per_position {
    ($k:ident => $e:expr) => {
        [
            { let $k = 0usize; $e }, { let $k = 1usize; $e }, { let $k = 2usize; $e },
            { let $k = 3usize; $e }, { let $k = 4usize; $e }, { let $k = 5usize; $e },
            { let $k = 6usize; $e }, { let $k = 7usize; $e }, { let $k = 8usize; $e },
            { let $k = 9usize; $e }, { let $k = 10usize; $e }, { let $k = 11usize; $e },
            { let $k = 12usize; $e }, { let $k = 13usize; $e }, { let $k = 14usize; $e },
            { let $k = 15usize; $e },
        ]
    };
}

/// `op` lane by lane.
#[inline(always)]
fn per_lane(a: &Lanes, b: &Lanes, op: impl Fn(u8, u8) -> u8) -> Lanes {
    let mut out = [0u8; LANES];
    for j in 0..LANES {
        out[j] = op(a[j], b[j]);
    }
    out
}

/// `min(a, b)` per lane.
#[inline(always)]
fn lanes_min(a: &Lanes, b: &Lanes) -> Lanes {
    per_lane(a, b, u8::min)
}

/// `max(a, b)` per lane.
#[inline(always)]
fn lanes_max(a: &Lanes, b: &Lanes) -> Lanes {
    per_lane(a, b, u8::max)
}

/// `a ⊖ b` per lane (saturating at 0).
#[inline(always)]
fn lanes_sub(a: &Lanes, b: &Lanes) -> Lanes {
    per_lane(a, b, u8::saturating_sub)
}

/// Per lane, over the 16 arcs of 9 contiguous circle pixels (`p[k][j]`: circle position `k` of
/// centre `j`), the `outer` of each arc's `inner`: with `inner = min`, `outer = max`, the
/// brightest arc's darkest pixel; with them swapped, the darkest arc's brightest pixel. Two
/// neighbouring arcs, from `k` and `k + 1` (`k` even), share the 8 pixels `k + 1 ..= k + 8`, so
/// the better of the two is `inner` of that run and of `outer(p[k], p[k + 9])`; the runs of 8
/// from odd positions come from runs of 2 and 4 from odd positions — 47 operations instead of
/// 80 for the arcs one by one.
#[inline(always)]
fn best_arcs(
    p: &[Lanes; 16],
    inner: impl Fn(&Lanes, &Lanes) -> Lanes,
    outer: impl Fn(&Lanes, &Lanes) -> Lanes,
) -> Lanes {
    // `r2[i]`: positions 2i+1, 2i+2; `r4[i]`: 2i+1 ..= 2i+4; their pairs 2i+1 ..= 2i+8. Written
    // out with constant indices so that every run stays in a register (loops over the 16
    // positions are not unrolled, and would keep the runs in memory).
    let r2 = [
        inner(&p[1], &p[2]),
        inner(&p[3], &p[4]),
        inner(&p[5], &p[6]),
        inner(&p[7], &p[8]),
        inner(&p[9], &p[10]),
        inner(&p[11], &p[12]),
        inner(&p[13], &p[14]),
        inner(&p[15], &p[0]),
    ];
    let r4 = [
        inner(&r2[0], &r2[1]),
        inner(&r2[1], &r2[2]),
        inner(&r2[2], &r2[3]),
        inner(&r2[3], &r2[4]),
        inner(&r2[4], &r2[5]),
        inner(&r2[5], &r2[6]),
        inner(&r2[6], &r2[7]),
        inner(&r2[7], &r2[0]),
    ];
    #[inline(always)]
    fn pair(
        p: &[Lanes; 16],
        r4: &[Lanes; 8],
        i: usize,
        inner: &impl Fn(&Lanes, &Lanes) -> Lanes,
        outer: &impl Fn(&Lanes, &Lanes) -> Lanes,
    ) -> Lanes {
        inner(&inner(&r4[i], &r4[(i + 2) & 7]), &outer(&p[2 * i], &p[(2 * i + 9) & 15]))
    }
    let pair = |i| pair(p, &r4, i, &inner, &outer);
    let (p01, p23) = (outer(&pair(0), &pair(1)), outer(&pair(2), &pair(3)));
    let (p45, p67) = (outer(&pair(4), &pair(5)), outer(&pair(6), &pair(7)));
    outer(&outer(&p01, &p23), &outer(&p45, &p67))
}

/// FAST for [`LANES`] centres at once, from their pixels `v` and their 16 circle pixels
/// (`circle[k]` for circle position `k`): per lane the strength of the strongest arc of 9 (darker
/// or brighter), which exceeds `threshold` exactly where the centre is a corner, its OpenCV score
/// then being the strength minus one. An arc's strength is its weakest contrast, saturated at 0
/// (`v ⊖ p` for a darker arc, `p ⊖ v` for a brighter one; a pixel on the wrong side counts 0,
/// which changes no arc above the threshold, and two arcs of 9 on 16 pixels share one, so at
/// most one polarity has an arc above 0). Saturated subtraction is monotone, so the strongest
/// darker arc is `v ⊖` the smallest over arcs of their brightest pixel, and the strongest
/// brighter arc the largest over arcs of their darkest pixel `⊖ v`: the arcs are searched on
/// the pixels themselves, two subtractions in all. All zeros when OpenCV's quick test (one of
/// positions 0 and 8 and one of 4 and 12 past the threshold) rejects every lane.
#[inline(always)]
#[allow(clippy::needless_range_loop)] // lane loops read several arrays at the same index
fn circle_strengths(v: &Lanes, circle: &[&Lanes; 16], threshold: u8) -> Lanes {
    let p = per_position!(k => *circle[k]);
    // Quick test: darker, `v ⊖ max(min(p0, p8), min(p4, p12))`; brighter, the dual.
    let dark_quick = lanes_sub(v, &lanes_max(&lanes_min(&p[0], &p[8]), &lanes_min(&p[4], &p[12])));
    let bright_quick = lanes_sub(&lanes_min(&lanes_max(&p[0], &p[8]), &lanes_max(&p[4], &p[12])), v);
    let quick = lanes_max(&dark_quick, &bright_quick);
    if quick.iter().fold(0u8, |m, &q| m.max(q)) <= threshold {
        return [0; LANES];
    }
    let dark = lanes_sub(v, &best_arcs(&p, lanes_max, lanes_min));
    let bright = lanes_sub(&best_arcs(&p, lanes_min, lanes_max), v);
    lanes_max(&dark, &bright)
}

/// The smallest and largest circle offset.
fn reach(offsets: &[isize; 16]) -> (isize, isize) {
    offsets.iter().fold((0, 0), |(lo, hi), &o| (lo.min(o), hi.max(o)))
}

crate::simd::multiversion! {
/// The OpenCV score at `threshold` (0 where there is no corner) of the `out.len()` centres from
/// `data[first]` on — one row of [`score_map_in`] — [`LANES`] at a time; the last chunk's extra
/// lanes are computed (on pixels that exist) and dropped. Centres whose chunk would reach past
/// the end of `data` go one by one. Every circle must start inside `data`.
fn score_centres(data: &[u8], first: usize, offsets: &[isize; 16], threshold: u8, out: &mut [u8]) {
    let (lowest, highest) = reach(offsets);
    let score = |strength: u8| if strength > threshold { strength - 1 } else { 0 };
    // Chunks whose circles lie inside `data`, and the part of `data` they reach.
    let chunks = data
        .len()
        .checked_sub(first + highest as usize + LANES)
        .map_or(0, |room| (room / LANES + 1).min(out.len().div_ceil(LANES)));
    let base = first.saturating_sub(lowest.unsigned_abs());
    let span = data.get(base..first + highest as usize + chunks * LANES).unwrap_or(&[]);
    let at = per_position!(k => (offsets[k] - lowest) as usize);
    let centre_at = (-lowest) as usize;
    let mut done = 0;
    for c in 0..if span.is_empty() { 0 } else { chunks } {
        let s = c * LANES;
        #[inline(always)]
        fn lanes(span: &[u8], at: usize) -> &Lanes {
            span[at..at + LANES].first_chunk::<LANES>().unwrap_or(&[0; LANES])
        }
        let circle = per_position!(k => lanes(span, s + at[k]));
        let end = (s + LANES).min(out.len());
        let dst = &mut out[s..end];
        let strengths = circle_strengths(lanes(span, s + centre_at), &circle, threshold);
        for (d, &st) in dst.iter_mut().zip(&strengths) {
            *d = score(st);
        }
        done = end;
    }
    for (j, d) in out.iter_mut().enumerate().skip(done) {
        *d = score(strength_at(data, first + j, offsets));
    }
}
}

/// The same strength for one centre, when a whole chunk would leave `data`.
fn strength_at(data: &[u8], centre: usize, offsets: &[isize; 16]) -> u8 {
    let v = i32::from(data[centre]);
    let diffs: [i16; 16] =
        std::array::from_fn(|k| (v - i32::from(data[(centre as isize + offsets[k]) as usize])) as i16);
    strongest_arc(&diffs, true).max(strongest_arc(&diffs, false)).max(0) as u8
}

/// Detects FAST-9 corners of `image` at `threshold`, appending them to `out` (non-max suppressed
/// over 3×3, as OpenCV). Corners are searched in `[3, w−3) × [3, h−3)`.
pub fn detect(image: ImageView<'_>, threshold: u8, out: &mut Vec<Corner>, scratch: &mut FastScratch) {
    let (w, h) = (image.width(), image.height());
    if w < 7 || h < 7 {
        return;
    }
    let (data, stride) = (image.data(), image.stride());
    let offsets: [isize; 16] = CIRCLE.map(|(dx, dy)| dx + dy * stride as isize);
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
            // A corner's score is at least its threshold; one of score 0 (threshold 0) is never
            // a maximum, as in OpenCV, so the nonzero scores are the corners that count.
            score_centres(data, i * stride + 3, &offsets, threshold, &mut scores[slot][3..w - 3]);
            let corners = scores[slot].iter().enumerate().filter(|&(_, &s)| s != 0);
            positions[slot].extend(corners.map(|(j, _)| j as u16));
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
pub fn score_map(image: ImageView<'_>, threshold: u8, map: &mut Vec<u8>) {
    let (w, h) = (image.width(), image.height());
    score_map_in(image, threshold, (3, 3, w.saturating_sub(3), h.saturating_sub(3)), map);
}

/// [`score_map`] for the centres in `x0..x1 × y0..y1` only (clipped to `[3, w−3) × [3, h−3)`);
/// the rest of the map is 0. Each chunk of centres is written whole (scores and zeros), so the
/// map is not cleared first.
pub fn score_map_in(
    image: ImageView<'_>,
    threshold: u8,
    (x0, y0, x1, y1): (usize, usize, usize, usize),
    map: &mut Vec<u8>,
) {
    let (w, h) = (image.width(), image.height());
    map.resize(w * h, 0);
    let (x0, y0, x1, y1) = (x0.max(3), y0.max(3), x1.min(w.saturating_sub(3)), y1.min(h.saturating_sub(3)));
    if x1 <= x0 || y1 <= y0 {
        map.fill(0);
        return;
    }
    map[..y0 * w].fill(0);
    map[y1 * w..].fill(0);
    let offsets: [isize; 16] = CIRCLE.map(|(dx, dy)| dx + dy * image.stride() as isize);
    for i in y0..y1 {
        let row = &mut map[i * w..(i + 1) * w];
        row[..x0].fill(0);
        row[x1..].fill(0);
        score_centres(image.data(), i * image.stride() + x0, &offsets, threshold, &mut row[x0..x1]);
    }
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
    if x1 < x0 + 7 || y1 < y0 + 7 || width == 0 {
        return;
    }
    let area = (x0 + 3, y0 + 3, (x1 - 3).min(width), y1 - 3);
    // The strips read whole lanes, up to 2 + LANES columns right of the last one's start.
    let (left, _, right, bottom) = area;
    let last_strip = left + (right.saturating_sub(left + 1) / LANES) * LANES;
    let reach = (bottom - 1) * width + last_strip + 1 + LANES;
    if map.len() < reach {
        padded_maxima(map, width, area, (x0, y0), threshold, out, reach);
    } else {
        area_maxima(map, width, area, (x0, y0), threshold, out);
    }
}

/// [`area_maxima`] on a copy of `map` padded with zeros to `len`, for windows whose last lanes
/// would read past a map that ends at the window (never a level's map in the extractor: its
/// cells stay 3 rows clear of the end).
#[cold]
fn padded_maxima(
    map: &[u8],
    width: usize,
    area: (usize, usize, usize, usize),
    origin: (usize, usize),
    threshold: u8,
    out: &mut Vec<Corner>,
    len: usize,
) {
    let mut padded = map.to_vec();
    padded.resize(len, 0);
    area_maxima(&padded, width, area, origin, threshold, out);
}

/// `LANES` scores of `map` from `start` on, by reference (a copy would go through memory);
/// [`window_corners`] makes sure they exist.
#[inline(always)]
fn map_lanes(map: &[u8], start: usize) -> &Lanes {
    map.get(start..).and_then(|s| s.first_chunk::<LANES>()).unwrap_or(&[0; LANES])
}

/// Lanes `j` with `first <= j < end`, as 0xFF; the others 0: two windows on constant
/// patterns (lane comparisons against an index get widened to 64 bits by the compiler).
#[inline(always)]
fn lane_mask(first: usize, end: usize) -> Lanes {
    const FROM: [u8; 2 * LANES] = {
        let mut p = [0u8; 2 * LANES];
        let mut j = LANES;
        while j < 2 * LANES {
            p[j] = 0xFF;
            j += 1;
        }
        p
    };
    const BEFORE: [u8; 2 * LANES] = {
        let mut p = [0u8; 2 * LANES];
        let mut j = 0;
        while j < LANES {
            p[j] = 0xFF;
            j += 1;
        }
        p
    };
    let window = |pattern: &'static [u8; 2 * LANES], at: usize| -> Lanes {
        *pattern[at.min(LANES)..].first_chunk::<LANES>().unwrap_or(&[0; LANES])
    };
    // FROM[LANES − first + j] is set for j ≥ first; BEFORE[LANES − end + j] for j < end.
    let (from, before) = (window(&FROM, LANES - first.min(LANES)), window(&BEFORE, LANES - end.min(LANES)));
    per_lane(&from, &before, |f, b| f & b)
}

/// `scores` under `mask` (0 where it is 0).
#[inline(always)]
fn masked(scores: &Lanes, mask: &Lanes) -> Lanes {
    per_lane(scores, mask, |s, m| s & m)
}

/// One map row around [`LANES`] columns, as the window sees it: the scores from `start` (one
/// column left of the first lane's), `start + 1` and `start + 2` — each lane's left neighbour,
/// itself and its right neighbour — under the area's column `masks`.
#[inline(always)]
fn area_row(map: &[u8], start: usize, masks: &[Lanes; 3]) -> [Lanes; 3] {
    [
        masked(map_lanes(map, start), &masks[0]),
        masked(map_lanes(map, start + 1), &masks[1]),
        masked(map_lanes(map, start + 2), &masks[2]),
    ]
}

crate::simd::multiversion! {
/// The body of [`window_corners`] for the detection area `left..right × top..bottom`: strips of
/// [`LANES`] columns, down each strip row by row (each row of scores read once), every centre
/// compared with its 8 neighbours, those outside the area counting 0; maxima from `threshold` up
/// are corners. FAST at `threshold` counts a pixel scoring below it as 0, but such a neighbour
/// is below every centre that could be a corner there, so the map's own scores decide alike.
/// Corners are pushed relative to `origin`, row-major (strips after the first are merged in).
#[allow(clippy::needless_range_loop)] // lane loops read several arrays at the same index
fn area_maxima(
    map: &[u8],
    width: usize,
    area: (usize, usize, usize, usize),
    origin: (usize, usize),
    threshold: u8,
    out: &mut Vec<Corner>,
) {
    let (left, top, right, bottom) = area;
    if right <= left || bottom <= top || left == 0 {
        return;
    }
    let first = out.len();
    for cx in (left..right).step_by(LANES) {
        // Lane `j` of shift `dx` is column `cx + j + dx − 1`, inside the area for
        // `left + 1 − dx − cx ≤ j < right + 1 − dx − cx`.
        let shifted = |dx: usize| lane_mask((left + 1).saturating_sub(cx + dx), (right + 1).saturating_sub(cx + dx));
        let masks = [shifted(0), shifted(1), shifted(2)];
        let outside = [[0u8; LANES]; 3];
        let mut above = outside;
        let mut here = area_row(map, top * width + cx - 1, &masks);
        for y in top..bottom {
            let below =
                if y + 1 < bottom { area_row(map, (y + 1) * width + cx - 1, &masks) } else { outside };
            let [a0, a1, a2] = above;
            let [b0, b1, b2] = here;
            let [c0, c1, c2] = below;
            // The score where the centre is a maximum, 0 elsewhere; then the nonzero bytes, eight
            // at a time (most words are zero).
            let mut maxima = [0u8; LANES];
            for j in 0..LANES {
                let around = a0[j].max(a1[j]).max(a2[j]).max(b0[j]).max(b2[j]).max(c0[j]).max(c1[j]).max(c2[j]);
                maxima[j] = if b1[j] > around && b1[j] >= threshold { b1[j] } else { 0 };
            }
            for (k, word) in maxima.chunks_exact(8).enumerate() {
                let mut word = u64::from_le_bytes(word.try_into().unwrap_or([0; 8]));
                while word != 0 {
                    let byte = word.trailing_zeros() as usize / 8;
                    word &= !(0xFF << (8 * byte));
                    let j = 8 * k + byte;
                    out.push(Corner { x: (cx + j - origin.0) as u16, y: (y - origin.1) as u16, score: maxima[j] });
                }
            }
            (above, here) = (here, below);
        }
    }
    if right - left > LANES {
        out[first..].sort_unstable_by_key(|c| (c.y, c.x));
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
        score_map(image, 7, &mut map);
        for (x0, y0, x1, y1) in
            [(0, 0, 36, 36), (30, 20, 66, 56), (50, 10, 96, 40), (10, 40, 40, 64), (60, 28, 96, 64)]
        {
            for t in [7u8, 20] {
                let cell = ImageView::new(&data[y0 * w + x0..], x1 - x0, y1 - y0, w).unwrap();
                let mut want = Vec::new();
                detect(cell, t, &mut want, &mut scratch);
                let mut got = Vec::new();
                window_corners(&map, w, (x0, y0, x1, y1), t, &mut got);
                assert_eq!(got, want, "window {:?} threshold {t}", (x0, y0, x1, y1));
                // A map that ends right after the window's last detection pixel: the same.
                let end = (y1 - 4) * w + x1 - 3;
                got.clear();
                window_corners(&map[..end], w, (x0, y0, x1, y1), t, &mut got);
                assert_eq!(got, want, "window {:?} threshold {t}, map cut at {end}", (x0, y0, x1, y1));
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
