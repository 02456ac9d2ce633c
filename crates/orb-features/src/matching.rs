//! Descriptor matching as ORB-SLAM2's `ORBmatcher` does it: Hamming distance, best-versus-second
//! ratio test, search in a window around a predicted position, and the rotation-consistency
//! histogram that keeps only the matches whose relative angle agrees with the dominant ones.

use crate::descriptor::{Descriptor, distance};
use crate::extractor::Keypoint;
use crate::image::ImageView;

/// ORB-SLAM2's strict distance threshold (`TH_LOW`).
pub const TH_LOW: u32 = 50;
/// ORB-SLAM2's loose distance threshold (`TH_HIGH`).
pub const TH_HIGH: u32 = 100;
/// Bins of the rotation histogram (`HISTO_LENGTH`).
pub const HISTO_LENGTH: usize = 30;

/// A correspondence between keypoint `query` of one set and `train` of another.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Match {
    /// Index in the query set.
    pub query: usize,
    /// Index in the train set.
    pub train: usize,
    /// Hamming distance of their descriptors, bits.
    pub distance: u32,
}

/// The best and second-best distances of `query` against `candidates` (`(index, descriptor)`),
/// with the best index: `(index, best, second)`, `second` being `u32::MAX` for one candidate.
pub fn nearest_two(
    query: &Descriptor,
    candidates: impl Iterator<Item = (usize, Descriptor)>,
) -> Option<(usize, u32, u32)> {
    let (mut best, mut best_d, mut second_d) = (None, u32::MAX, u32::MAX);
    for (i, d) in candidates {
        let dist = distance(query, &d);
        if dist < best_d {
            second_d = best_d;
            best_d = dist;
            best = Some(i);
        } else if dist < second_d {
            second_d = dist;
        }
    }
    best.map(|b| (b, best_d, second_d))
}

fn accept(best_d: u32, second_d: u32, max_distance: u32, ratio: Option<f32>) -> bool {
    best_d <= max_distance && ratio.is_none_or(|r| (best_d as f32) < r * second_d as f32)
}

/// For every query descriptor, the nearest train descriptor, kept when its distance is at most
/// `max_distance` and (with `ratio`) below `ratio` times the second nearest. Several queries may
/// take the same train descriptor.
pub fn match_brute_force(
    query: &[Descriptor],
    train: &[Descriptor],
    max_distance: u32,
    ratio: Option<f32>,
) -> Vec<Match> {
    query
        .iter()
        .enumerate()
        .filter_map(|(q, d)| {
            let (t, best_d, second_d) = nearest_two(d, train.iter().copied().enumerate())?;
            accept(best_d, second_d, max_distance, ratio).then_some(Match {
                query: q,
                train: t,
                distance: best_d,
            })
        })
        .collect()
}

/// Keypoints bucketed on a grid over the image, for area queries (ORB-SLAM2's 64×48 frame grid).
#[derive(Clone, Debug)]
pub struct FeatureGrid {
    cols: usize,
    rows: usize,
    cell_w: f32,
    cell_h: f32,
    cells: Vec<Vec<u32>>,
}

impl FeatureGrid {
    /// Columns and rows of ORB-SLAM2's grid.
    pub const COLS: usize = 64;
    /// Rows of ORB-SLAM2's grid.
    pub const ROWS: usize = 48;

    /// Buckets `keypoints` of an image of `width × height` pixels.
    pub fn new(keypoints: &[Keypoint], width: usize, height: usize) -> Self {
        let (cols, rows) = (Self::COLS, Self::ROWS);
        let (cell_w, cell_h) = (width.max(1) as f32 / cols as f32, height.max(1) as f32 / rows as f32);
        let mut cells = vec![Vec::new(); cols * rows];
        for (i, kp) in keypoints.iter().enumerate() {
            let (cx, cy) = ((kp.x / cell_w).floor(), (kp.y / cell_h).floor());
            if cx >= 0.0 && cy >= 0.0 && (cx as usize) < cols && (cy as usize) < rows {
                cells[cy as usize * cols + cx as usize].push(i as u32);
            }
        }
        Self { cols, rows, cell_w, cell_h, cells }
    }

    /// Indices of the keypoints within `radius` pixels (in x and in y) of `(x, y)` whose octave is
    /// in `levels`, appended to `out`.
    pub fn in_area(
        &self,
        keypoints: &[Keypoint],
        (x, y): (f32, f32),
        radius: f32,
        levels: std::ops::RangeInclusive<u8>,
        out: &mut Vec<usize>,
    ) {
        let clamp = |v: f32, n: usize| (v.max(0.0) as usize).min(n - 1);
        let (c0, c1) = (
            clamp(((x - radius) / self.cell_w).floor(), self.cols),
            clamp(((x + radius) / self.cell_w).floor(), self.cols),
        );
        let (r0, r1) = (
            clamp(((y - radius) / self.cell_h).floor(), self.rows),
            clamp(((y + radius) / self.cell_h).floor(), self.rows),
        );
        for r in r0..=r1 {
            for c in c0..=c1 {
                for &i in &self.cells[r * self.cols + c] {
                    let kp = &keypoints[i as usize];
                    if (kp.x - x).abs() <= radius && (kp.y - y).abs() <= radius && levels.contains(&kp.octave)
                    {
                        out.push(i as usize);
                    }
                }
            }
        }
    }
}

/// For every query with a predicted position in the train image, the best train keypoint within
/// `radius` pixels of it (levels `levels` of the train set), accepted as in
/// [`match_brute_force`]; then each train keypoint keeps only its best query.
#[allow(clippy::too_many_arguments)]
pub fn match_in_window(
    query_descriptors: &[Descriptor],
    predicted: &[Option<(f32, f32)>],
    train: &[Keypoint],
    train_descriptors: &[Descriptor],
    grid: &FeatureGrid,
    radius: f32,
    levels: std::ops::RangeInclusive<u8>,
    max_distance: u32,
    ratio: Option<f32>,
) -> Vec<Match> {
    let mut candidates = Vec::new();
    let mut best_for_train: Vec<Option<Match>> = vec![None; train.len()];
    for (q, (d, p)) in query_descriptors.iter().zip(predicted).enumerate() {
        let Some(p) = *p else { continue };
        candidates.clear();
        grid.in_area(train, p, radius, levels.clone(), &mut candidates);
        let Some((t, best_d, second_d)) =
            nearest_two(d, candidates.iter().map(|&i| (i, train_descriptors[i])))
        else {
            continue;
        };
        if accept(best_d, second_d, max_distance, ratio)
            && best_for_train[t].is_none_or(|m| best_d < m.distance)
        {
            best_for_train[t] = Some(Match { query: q, train: t, distance: best_d });
        }
    }
    let mut matches: Vec<Match> = best_for_train.into_iter().flatten().collect();
    matches.sort_by_key(|m| m.query);
    matches
}

/// The histogram bin of a relative rotation, ORB-SLAM2's way: `round(rot / HISTO_LENGTH)` with
/// `rot` in degrees, so only the first 13 of the 30 bins are used (bins of 30°). Kept as ORB-SLAM2
/// has it because its tuned thresholds assume it.
pub fn rotation_bin(query_angle_deg: f32, train_angle_deg: f32) -> usize {
    let mut rot = query_angle_deg - train_angle_deg;
    if rot < 0.0 {
        rot += 360.0;
    }
    let bin = (rot * (1.0 / HISTO_LENGTH as f32)).round() as usize;
    if bin >= HISTO_LENGTH { 0 } else { bin }
}

/// The three fullest bins of a histogram, dropping the second (third) when it holds less than a
/// tenth of the first (second), as ORB-SLAM2's `ComputeThreeMaxima`.
pub fn three_maxima(counts: &[usize; HISTO_LENGTH]) -> [Option<usize>; 3] {
    let (mut max, mut ind) = ([0usize; 3], [None; 3]);
    for (i, &s) in counts.iter().enumerate() {
        if s > max[0] {
            max = [s, max[0], max[1]];
            ind = [Some(i), ind[0], ind[1]];
        } else if s > max[1] {
            max = [max[0], s, max[1]];
            ind = [ind[0], Some(i), ind[1]];
        } else if s > max[2] {
            max[2] = s;
            ind[2] = Some(i);
        }
    }
    if (max[1] as f32) < 0.1 * max[0] as f32 {
        ind[1] = None;
        ind[2] = None;
    } else if (max[2] as f32) < 0.1 * max[1] as f32 {
        ind[2] = None;
    }
    ind
}

/// Keeps the matches whose relative rotation falls in one of the three dominant bins.
pub fn filter_by_rotation(matches: &[Match], query: &[Keypoint], train: &[Keypoint]) -> Vec<Match> {
    let bins: Vec<usize> =
        matches.iter().map(|m| rotation_bin(query[m.query].angle_deg, train[m.train].angle_deg)).collect();
    let mut counts = [0usize; HISTO_LENGTH];
    for &b in &bins {
        counts[b] += 1;
    }
    let keep = three_maxima(&counts);
    matches.iter().zip(&bins).filter(|(_, b)| keep.contains(&Some(**b))).map(|(m, _)| *m).collect()
}

/// Half-width of ORB-SLAM2's stereo refinement window (an 11 × 11 window).
pub const SAD_WINDOW: usize = 5;
/// Offsets the stereo refinement tries: the descriptor match's column `−5..=5`.
pub const SAD_OFFSETS: usize = 11;

/// Lanes of the SAD kernel: the offsets, rounded up to a vector of 16-bit sums.
const SAD_LANES: usize = 16;

/// The sums of absolute differences of ORB-SLAM2's stereo refinement (`ComputeStereoMatches`):
/// the 11 × 11 window of `left` centred at `left_centre` (column, row) against the 11 × 11
/// windows of `right` on the same row centred at columns `right_first + k`, `k` in `0..11`, every
/// window taken relative to its own centre pixel. `None` unless every window lies inside its
/// image (the two images may differ in width).
///
/// ORB-SLAM2 sums in `f32`; every term is an integer and every partial sum below 2²⁴, so those
/// sums are exact and equal these integer ones (at most 121 · 510, within 16 bits). The offsets
/// are the lanes of the vector code (16, the last five computed and dropped).
pub fn stereo_sads(
    left: &ImageView<'_>,
    right: &ImageView<'_>,
    left_centre: (usize, usize),
    right_first: usize,
) -> Option<[u16; SAD_OFFSETS]> {
    let (x, y) = left_centre;
    let w = SAD_WINDOW;
    let fits = x >= w
        && y >= w
        && x + w < left.width()
        && y + w < left.height().min(right.height())
        && right_first >= w
        && right_first + SAD_OFFSETS - 1 + w < right.width();
    // The kernel returns all its lanes: computed, they cost nothing, and left for the compiler to
    // drop they would break its vector code into pieces.
    fits.then(|| {
        let lanes = sads_kernel(left, right, x, y, right_first);
        std::array::from_fn(|k| lanes[k])
    })
}

crate::simd::multiversion! {
#[allow(clippy::needless_range_loop)] // lanes of three arrays at the same index
fn sads_kernel(left: &ImageView<'_>, right: &ImageView<'_>, x: usize, y: usize, right_first: usize) -> [u16; SAD_LANES] {
    const LANES: usize = SAD_LANES;
    const SPAN: usize = LANES + 2 * SAD_WINDOW;
    let w = SAD_WINDOW;
    let start = right_first - w;
    // The right row's pixels from the first window's left edge: lane `k` of the window row
    // shifted by `dx` is at `k + dx`. Read in place; a row too short for the dropped lanes is
    // copied out with zeros after its end.
    #[inline(always)]
    fn span<'a>(row: &'a [u8], start: usize, padded: &'a mut [u8; SPAN]) -> &'a [u8] {
        match row.get(start..start + SPAN) {
            Some(pixels) => pixels,
            None => {
                *padded = [0; SPAN];
                let n = row.len().saturating_sub(start).min(SPAN);
                padded[..n].copy_from_slice(&row[start..start + n]);
                &padded[..]
            }
        }
    }
    let mut padded = [0u8; SPAN];
    let centre_l = i16::from(left.row(y)[x]);
    let centre_row = span(right.row(y), start, &mut padded);
    let centres_r: [i16; LANES] = std::array::from_fn(|k| i16::from(centre_row[k + w]));
    let mut sums = [0u16; LANES];
    for v in y - w..=y + w {
        let lrow = &left.row(v)[x - w..=x + w];
        let r = span(right.row(v), start, &mut padded);
        for (dx, &l) in lrow.iter().enumerate() {
            // left − its centre − (right − its centre), as one difference per lane.
            let a = i16::from(l) - centre_l;
            let shifted = &r[dx..dx + LANES];
            for k in 0..LANES {
                sums[k] = sums[k].wrapping_add((a + centres_r[k]).abs_diff(i16::from(shifted[k])));
            }
        }
    }
    sums
}
}

#[cfg(test)]
mod tests {
    use super::*;

    fn kp(x: f32, y: f32, angle_deg: f32) -> Keypoint {
        Keypoint { x, y, octave: 0, angle_deg, response: 1.0, size: 31.0 }
    }

    fn descriptor(seed: u8) -> Descriptor {
        std::array::from_fn(|i| (seed as usize * 37 + i * 101) as u8 ^ seed.rotate_left(i as u32 % 8))
    }

    #[test]
    fn brute_force_with_ratio() {
        let train: Vec<Descriptor> = (0..20).map(descriptor).collect();
        let mut query = train[7];
        query[0] ^= 0b111; // 3 bits away from train 7
        let m = match_brute_force(&[query], &train, TH_LOW, Some(0.7));
        assert_eq!(m, vec![Match { query: 0, train: 7, distance: 3 }]);
        // Two equally good candidates fail the ratio test.
        let twins = vec![train[7], train[7]];
        assert!(match_brute_force(&[query], &twins, TH_LOW, Some(0.9)).is_empty());
        assert_eq!(match_brute_force(&[query], &twins, TH_LOW, None).len(), 1);
    }

    #[test]
    fn window_search_finds_the_nearby_match_only() {
        let train_kps = vec![kp(100.0, 100.0, 0.0), kp(300.0, 200.0, 0.0)];
        let train_desc = vec![descriptor(1), descriptor(2)];
        let grid = FeatureGrid::new(&train_kps, 640, 480);
        let predicted = vec![Some((103.0, 98.0)), Some((10.0, 10.0))];
        let m = match_in_window(
            &[descriptor(1), descriptor(2)],
            &predicted,
            &train_kps,
            &train_desc,
            &grid,
            10.0,
            0..=7,
            TH_HIGH,
            None,
        );
        assert_eq!(m, vec![Match { query: 0, train: 0, distance: 0 }]);
    }

    #[test]
    fn rotation_histogram_keeps_the_dominant_rotation() {
        assert_eq!(rotation_bin(10.0, 10.0), 0);
        assert_eq!(rotation_bin(100.0, 10.0), 3);
        assert_eq!(rotation_bin(10.0, 20.0), 12); // 350° / 30 rounds to 12
        // 20 matches rotated by 90°, one by 195°: less than a tenth of the peak, it is dropped.
        let query: Vec<Keypoint> =
            (0..21).map(|i| kp(i as f32, 0.0, if i < 20 { 95.0 } else { 200.0 })).collect();
        let train: Vec<Keypoint> = (0..21).map(|i| kp(i as f32, 0.0, 5.0)).collect();
        let matches: Vec<Match> = (0..21).map(|i| Match { query: i, train: i, distance: 10 }).collect();
        let kept = filter_by_rotation(&matches, &query, &train);
        assert_eq!(kept.len(), 20);
        assert!(kept.iter().all(|m| m.query < 20));
        assert_eq!(
            three_maxima(&{
                let mut c = [0; HISTO_LENGTH];
                c[3] = 20;
                c[6] = 1;
                c
            }),
            [Some(3), None, None]
        );
    }
}
