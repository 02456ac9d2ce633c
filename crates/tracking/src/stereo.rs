//! Stereo matching of a rectified pair as ORB-SLAM2's `Frame::ComputeStereoMatches`: for each left
//! keypoint, the best right keypoint by descriptor on its row band and in the disparity range,
//! refined by SAD over an 11×11 window at the keypoint's level, a parabola fit for the sub-pixel,
//! and a final rejection of matches whose SAD is far above the median.

use orb_features::matching::{TH_HIGH, TH_LOW};
use orb_features::{Features, ImageView, distance};

/// A left keypoint's match in the right image.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StereoMatch {
    /// Column of the match in the right image, level-0 pixels.
    pub u_right: f32,
    /// Depth of the point along the optical axis, metres (`bf / disparity`).
    pub depth_m: f32,
}

/// One image of the pair: its features and the pyramid levels they were extracted from.
#[derive(Clone, Copy)]
pub struct StereoView<'a> {
    /// Keypoints and descriptors.
    pub features: &'a Features,
    /// The unblurred pyramid levels, finest first, without border (`Pyramid::views` on the CPU,
    /// the pyramid read back on the GPU).
    pub levels: &'a [ImageView<'a>],
}

const WINDOW: isize = 5;
const SEARCH: isize = 5;

/// Offsets searched around the descriptor match, `−SEARCH..=SEARCH`.
const OFFSETS: usize = (2 * SEARCH + 1) as usize;

/// SADs of the `(2w+1)²` left window at `(ul, vl)` against the right windows at `ur0 + inc` for
/// every `inc` in `−SEARCH..=SEARCH`, each window made relative to its centre pixel. ORB-SLAM2
/// computes them in `f32` (through OpenCV's `norm(NORM_L1)`); every term and partial sum is an
/// integer below 2²⁴, so those sums are exact and equal these integer ones, which run as vector
/// code across the offsets (16 lanes, the last five computed and dropped). The windows must lie
/// inside both images.
#[allow(clippy::needless_range_loop)] // lanes of three arrays at the same index
fn window_sads(
    left: &ImageView<'_>,
    right: &ImageView<'_>,
    (ul, vl): (isize, isize),
    ur0: isize,
) -> [f32; OFFSETS] {
    const LANES: usize = 16;
    // Sixteen pixels of a row from `start` (zeros past its end).
    let lanes = |row: &[u8], start: usize| -> [i16; LANES] {
        let mut out = [0i16; LANES];
        match row.get(start..start + LANES) {
            Some(pixels) => out.iter_mut().zip(pixels).for_each(|(o, &p)| *o = i16::from(p)),
            None => out.iter_mut().zip(row.get(start..).unwrap_or(&[])).for_each(|(o, &p)| *o = i16::from(p)),
        }
        out
    };
    let first = (ur0 - SEARCH) as usize;
    let centre_l = i16::from(left.row(vl as usize)[ul as usize]);
    let centres_r = lanes(right.row(vl as usize), first);
    // Terms are at most 510 and there are 121: the sums fit 16 bits.
    let mut sums = [0u16; LANES];
    for dy in -WINDOW..=WINDOW {
        let (lrow, rrow) = (left.row((vl + dy) as usize), right.row((vl + dy) as usize));
        for dx in -WINDOW..=WINDOW {
            let a = i16::from(lrow[(ul + dx) as usize]) - centre_l;
            let r = lanes(rrow, (first as isize + dx) as usize);
            for i in 0..LANES {
                sums[i] += (a - (r[i] - centres_r[i])).unsigned_abs();
            }
        }
    }
    std::array::from_fn(|i| f32::from(sums[i]))
}

/// Matches every left keypoint to the right image. `scales` are the pyramid's level scales, `bf`
/// the baseline times fx (pixel·metres), `baseline_m` the baseline (the closest depth searched).
pub fn match_stereo(
    left: StereoView<'_>,
    right: StereoView<'_>,
    scales: &[f32],
    bf: f32,
    baseline_m: f32,
) -> Vec<Option<StereoMatch>> {
    let (lk, rk) = (&left.features.keypoints, &right.features.keypoints);
    let mut out = vec![None; lk.len()];
    let Some(level0) = left.levels.first() else { return out };
    let rows = level0.height();
    // Right keypoints by the rows their band covers (±2 · scale).
    let mut by_row: Vec<Vec<u32>> = vec![Vec::new(); rows];
    for (i, kp) in rk.iter().enumerate() {
        let r = 2.0 * scales[kp.octave as usize];
        let (lo, hi) = ((kp.y - r).floor().max(0.0) as usize, ((kp.y + r).ceil() as usize).min(rows - 1));
        for row in &mut by_row[lo..=hi] {
            row.push(i as u32);
        }
    }
    let (min_z, min_d) = (baseline_m, 0.0f32);
    let max_d = bf / min_z;
    let th_orb = (TH_HIGH + TH_LOW) / 2;
    let mut accepted: Vec<(i32, usize)> = Vec::new();
    for (il, kp) in lk.iter().enumerate() {
        let Some(candidates) = by_row.get(kp.y as usize) else { continue };
        let (min_u, max_u) = (kp.x - max_d, kp.x - min_d);
        if candidates.is_empty() || max_u < 0.0 {
            continue;
        }
        let level = i32::from(kp.octave);
        let (mut best, mut best_idx) = (TH_HIGH, None);
        for &ir in candidates {
            let kr = &rk[ir as usize];
            if i32::from(kr.octave) < level - 1
                || i32::from(kr.octave) > level + 1
                || kr.x < min_u
                || kr.x > max_u
            {
                continue;
            }
            let d = distance(&left.features.descriptors[il], &right.features.descriptors[ir as usize]);
            if d < best {
                best = d;
                best_idx = Some(ir as usize);
            }
        }
        let Some(ir) = best_idx.filter(|_| best < th_orb) else { continue };
        let octave = kp.octave as usize;
        let (Some(l_img), Some(r_img)) = (left.levels.get(octave), right.levels.get(octave)) else {
            continue;
        };
        let inv = 1.0 / scales[octave];
        let ul = (kp.x * inv).round() as isize;
        let vl = (kp.y * inv).round() as isize;
        let ur0 = (rk[ir].x * inv).round() as isize;
        let (w, h) = (l_img.width() as isize, l_img.height() as isize);
        if (r_img.width(), r_img.height()) != (l_img.width(), l_img.height()) {
            continue;
        }
        let ini_u = ur0 + SEARCH - WINDOW;
        let end_u = ur0 + SEARCH + WINDOW + 1;
        if ini_u < 0
            || end_u >= w
            || ur0 - SEARCH - WINDOW < 0
            || ul - WINDOW < 0
            || ul + WINDOW >= w
            || vl - WINDOW < 0
            || vl + WINDOW >= h
        {
            continue;
        }
        let (mut best_sad, mut best_inc) = (i32::MAX, 0isize);
        let sads = window_sads(l_img, r_img, (ul, vl), ur0);
        for inc in -SEARCH..=SEARCH {
            let d = sads[(SEARCH + inc) as usize];
            // ORB-SLAM2 keeps the best SAD in an int: the comparison is against the truncated value.
            if d < best_sad as f32 {
                best_sad = d as i32;
                best_inc = inc;
            }
        }
        if best_inc == -SEARCH || best_inc == SEARCH {
            continue;
        }
        let (d1, d2, d3) = (
            sads[(SEARCH + best_inc - 1) as usize],
            sads[(SEARCH + best_inc) as usize],
            sads[(SEARCH + best_inc + 1) as usize],
        );
        let delta = (d1 - d3) / (2.0 * (d1 + d3 - 2.0 * d2));
        if !(-1.0..=1.0).contains(&delta) {
            continue;
        }
        let mut best_ur = scales[octave] * (ur0 as f32 + best_inc as f32 + delta);
        let mut disparity = kp.x - best_ur;
        if disparity >= min_d && disparity < max_d {
            if disparity <= 0.0 {
                disparity = 0.01;
                best_ur = kp.x - 0.01;
            }
            out[il] = Some(StereoMatch { u_right: best_ur, depth_m: bf / disparity });
            accepted.push((best_sad, il));
        }
    }
    if accepted.is_empty() {
        return out;
    }
    accepted.sort_unstable();
    let median = accepted[accepted.len() / 2].0 as f32;
    let threshold = 1.5 * 1.4 * median;
    for &(sad, il) in accepted.iter().rev() {
        if (sad as f32) < threshold {
            break;
        }
        out[il] = None;
    }
    out
}
