//! Keypoint orientation by the intensity centroid of a circular patch of radius 15.

/// Radius of the orientation patch, pixels (ORB-SLAM2's `HALF_PATCH_SIZE`).
pub const HALF_PATCH_SIZE: usize = 15;

/// Half-widths of the circular patch per row offset `v = 0..=15`, made symmetric as ORB-SLAM2 does.
pub fn circle_half_widths() -> [usize; HALF_PATCH_SIZE + 1] {
    let mut umax = [0usize; HALF_PATCH_SIZE + 1];
    let r = HALF_PATCH_SIZE as f32;
    let vmax = (r * std::f32::consts::SQRT_2 / 2.0 + 1.0).floor() as usize;
    let vmin = (r * std::f32::consts::SQRT_2 / 2.0).ceil() as usize;
    let hp2 = (HALF_PATCH_SIZE * HALF_PATCH_SIZE) as f64;
    for (v, u) in umax.iter_mut().enumerate().take(vmax + 1) {
        *u = (hp2 - (v * v) as f64).sqrt().round_ties_even() as usize;
    }
    let mut v0 = 0;
    for v in (vmin..=HALF_PATCH_SIZE).rev() {
        while umax[v0] == umax[v0 + 1] {
            v0 += 1;
        }
        umax[v] = v0;
        v0 += 1;
    }
    umax
}

/// OpenCV's `fastAtan2`: `atan2(y, x)` in degrees, `[0, 360)`, by a 7th-order polynomial accurate
/// to about 0.01°. The descriptor depends on these exact bits.
pub fn fast_atan2_deg(y: f32, x: f32) -> f32 {
    const SCALE: f32 = (180.0 / std::f64::consts::PI) as f32;
    let p1 = (0.999_787_841_279_480_7_f64 as f32) * SCALE;
    let p3 = (-0.325_808_397_464_097_5_f64 as f32) * SCALE;
    let p5 = (0.155_578_651_846_328_1_f64 as f32) * SCALE;
    let p7 = (-0.044_326_555_547_921_28_f64 as f32) * SCALE;
    let (ax, ay) = (x.abs(), y.abs());
    let mut a = if ax >= ay {
        let c = ay / (ax + f64::EPSILON as f32);
        let c2 = c * c;
        (((p7 * c2 + p5) * c2 + p3) * c2 + p1) * c
    } else {
        let c = ax / (ay + f64::EPSILON as f32);
        let c2 = c * c;
        90.0 - (((p7 * c2 + p5) * c2 + p3) * c2 + p1) * c
    };
    if x < 0.0 {
        a = 180.0 - a;
    }
    if y < 0.0 {
        a = 360.0 - a;
    }
    a
}

/// Columns read per patch row by [`ic_angle_deg`]: `u = −15 ..= 16`.
const ROW: usize = 32;

/// The circular patch of the intensity centroid: ORB-SLAM2's half-widths per row offset
/// ([`circle_half_widths`]) and, per row offset `v`, the mask of the columns `u = −15 ..= 16`
/// inside the circle (0xFF where `|u| ≤ umax[v]`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CirclePatch {
    half_widths: [usize; HALF_PATCH_SIZE + 1],
    masks: [[u8; ROW]; HALF_PATCH_SIZE + 1],
}

impl Default for CirclePatch {
    fn default() -> Self {
        Self::new()
    }
}

impl CirclePatch {
    /// The patch of radius [`HALF_PATCH_SIZE`]. Kept out of line: masks the compiler could
    /// fold into the angle's code get turned into per-lane shuffles, slower than the masks.
    #[inline(never)]
    pub fn new() -> Self {
        let half_widths = circle_half_widths();
        let masks = half_widths.map(|d| {
            std::array::from_fn(|i| {
                if (i as isize - HALF_PATCH_SIZE as isize).unsigned_abs() <= d { 0xFF } else { 0 }
            })
        });
        Self { half_widths, masks }
    }
}

/// The intensity-centroid angle, degrees, of the patch centred at `centre` (an index into `data`
/// whose rows are `stride` apart; the 15-pixel neighbourhood must be inside `data`).
///
/// Each row pair `±v` is read as 32 bytes from `u = −15` and masked to the circle, so that the
/// sums run as vector code in 16-bit lanes (integer sums: the order changes nothing). Per
/// column, `Σᵥ (p + m)` (at most 31 · 255) and `Σᵥ v·(p − m)` (at most 120 · 255, made as a
/// running sum of running sums from `v = 15` down, no multiplications) fit `i16`; the weights
/// `u` are applied once, to the column sums.
#[inline(always)]
pub fn ic_angle_deg(data: &[u8], stride: usize, centre: usize, circle: &CirclePatch) -> f32 {
    const R: usize = HALF_PATCH_SIZE;
    // The rows −15..=15, each read from u = −15 for 32 bytes.
    let patch =
        (centre.checked_sub(R * stride + R)).and_then(|first| data.get(first..first + 2 * R * stride + ROW));
    let Some(patch) = patch else {
        return ic_angle_deg_scalar(data, stride, centre, &circle.half_widths);
    };
    /// Row `v` of the patch under `mask`, widened.
    #[inline(always)]
    fn masked(patch: &[u8], stride: usize, v: isize, mask: &[u8; ROW]) -> [i16; ROW] {
        let start = (R as isize + v) as usize * stride;
        let row = patch[start..].first_chunk::<ROW>().unwrap_or(&[0; ROW]);
        let mut out = [0i16; ROW];
        for i in 0..ROW {
            out[i] = i16::from(row[i] & mask[i]);
        }
        out
    }
    let mut sums = masked(patch, stride, 0, &circle.masks[0]);
    let (mut running, mut weighted) = ([0i16; ROW], [0i16; ROW]);
    for v in (1..=R).rev() {
        let mask = &circle.masks[v];
        let (plus, minus) =
            (masked(patch, stride, v as isize, mask), masked(patch, stride, -(v as isize), mask));
        for i in 0..ROW {
            sums[i] += plus[i] + minus[i];
            running[i] += plus[i] - minus[i];
            weighted[i] += running[i];
        }
    }
    let (mut m_10, mut m_01) = (0i32, 0i32);
    for i in 0..ROW {
        m_10 += (i as i32 - R as i32) * i32::from(sums[i]);
        m_01 += i32::from(weighted[i]);
    }
    fast_atan2_deg(m_01 as f32, m_10 as f32)
}

/// [`ic_angle_deg`] one pixel at a time, for a patch at the very end of `data` (where a 32-byte
/// row read would leave it).
fn ic_angle_deg_scalar(
    data: &[u8],
    stride: usize,
    centre: usize,
    umax: &[usize; HALF_PATCH_SIZE + 1],
) -> f32 {
    let r = HALF_PATCH_SIZE as isize;
    let at = |offset: isize| i32::from(data[(centre as isize + offset) as usize]);
    let mut m_10 = 0i32;
    let mut m_01 = 0i32;
    for u in -r..=r {
        m_10 += u as i32 * at(u);
    }
    let step = stride as isize;
    for v in 1..=r {
        let d = umax[v as usize] as isize;
        let mut v_sum = 0;
        for u in -d..=d {
            let plus = at(u + v * step);
            let minus = at(u - v * step);
            v_sum += plus - minus;
            m_10 += u as i32 * (plus + minus);
        }
        m_01 += v as i32 * v_sum;
    }
    fast_atan2_deg(m_01 as f32, m_10 as f32)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn circle_matches_orbslam2() {
        assert_eq!(circle_half_widths(), [15, 15, 15, 15, 14, 14, 14, 13, 13, 12, 11, 10, 9, 8, 6, 3]);
    }

    #[test]
    fn fast_atan2_is_close_to_atan2() {
        for i in 0..720 {
            let angle = (i as f32 * 0.5).to_radians();
            let (y, x) = (angle.sin() * 100.0, angle.cos() * 100.0);
            let want = y.atan2(x).to_degrees().rem_euclid(360.0);
            let got = fast_atan2_deg(y, x);
            let diff = (got - want).abs().min(360.0 - (got - want).abs());
            assert!(diff < 0.02, "{i}: {got} vs {want}");
        }
    }

    #[test]
    fn row_vectors_equal_pixel_by_pixel_sums() {
        let (w, h) = (45, 40);
        let data: Vec<u8> = (0..w * h).map(|i: usize| (i.wrapping_mul(2_654_435_761) >> 11) as u8).collect();
        let umax = circle_half_widths();
        // (29, 24) and (15, 24): the last row ends within 32 bytes of the buffer's end (the
        // pixel-by-pixel fallback); the others read whole rows.
        for (x, y) in [(15, 15), (22, 20), (29, 24), (15, 24)] {
            let centre = y * w + x;
            assert_eq!(
                ic_angle_deg(&data, w, centre, &CirclePatch::new()),
                ic_angle_deg_scalar(&data, w, centre, &umax)
            );
        }
    }

    #[test]
    fn a_bright_right_half_points_right() {
        let (w, h) = (41, 41);
        let data: Vec<u8> = (0..w * h).map(|i| if i % w > 20 { 200 } else { 20 }).collect();
        let angle = ic_angle_deg(&data, w, 20 * w + 20, &CirclePatch::new());
        assert!(!(0.5..=359.5).contains(&angle), "{angle}");
    }
}
