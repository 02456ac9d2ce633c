//! Rotated BRIEF descriptors: 256 intensity comparisons of the blurred level, rotated by the
//! keypoint's angle, as ORB-SLAM2's `computeOrbDescriptor`.

pub use crate::pattern::PAIRS;

/// A 256-bit binary descriptor.
pub type Descriptor = [u8; 32];

/// The pattern's 512 test points, the first points of the 256 pairs then their second points, as
/// `f32` columns so that the rotation of all of them runs as vector code.
const POINTS: ([f32; 512], [f32; 512]) = {
    let (mut xs, mut ys) = ([0f32; 512], [0f32; 512]);
    let mut i = 0;
    while i < 256 {
        xs[i] = PAIRS[i][0] as f32;
        ys[i] = PAIRS[i][1] as f32;
        xs[256 + i] = PAIRS[i][2] as f32;
        ys[256 + i] = PAIRS[i][3] as f32;
        i += 1;
    }
    (xs, ys)
};

/// The farthest a rotated test point lies from the keypoint along either axis, pixels: the
/// pattern's points are within `13·√2 < 18.5` of it, so their rounded rotations within 18.
const REACH: usize = 18;
/// Side of the square of pixels the rotated pattern can sample.
const SIDE: usize = 2 * REACH + 1;
/// Size of the local copy of that square: a power of two above `SIDE²`, so that a masked index
/// needs no bounds check.
const PATCH: usize = 2048;
const _: () = assert!(SIDE * SIDE <= PATCH);

/// The descriptor of the keypoint at pixel `(x, y)` (rounded level coordinates) with angle
/// `angle_deg`, from the blurred level `blurred` (`width` pixels a row, tightly packed).
///
/// Like ORB-SLAM2, the sampling addresses the level's buffer directly, so a rotated test point
/// that falls a pixel or two past the left or right edge reads the neighbouring row; points
/// beyond the buffer read 0. The 512 rotated offsets are computed first, in one loop the
/// compiler vectorizes (the same `f32` products, sums and roundings as one point at a time), then
/// sampled — from a copy of the 37×37 pixels around the keypoint where they lie inside the image
/// (always, for keypoints the extractor finds), which stays in the L1 cache.
pub fn compute(blurred: &[u8], width: usize, x: usize, y: usize, angle_deg: f32) -> Descriptor {
    describe(blurred, width, (x, y), angle_deg, &mut [0; PATCH])
}

/// [`compute`] for each of `keypoints` (`(x, y, angle_deg)`), appended to `out`, with one buffer
/// for the patches of all.
pub(crate) fn compute_all(
    blurred: &[u8],
    width: usize,
    keypoints: impl Iterator<Item = (usize, usize, f32)>,
    out: &mut Vec<Descriptor>,
) {
    let mut patch = [0; PATCH];
    out.extend(keypoints.map(|(x, y, angle)| describe(blurred, width, (x, y), angle, &mut patch)));
}

crate::simd::multiversion! {
/// The body of [`compute`]; `patch` receives the keypoint's surroundings (what it held before
/// is never read).
fn describe(blurred: &[u8], width: usize, at: (usize, usize), angle_deg: f32, patch: &mut [u8; PATCH]) -> Descriptor {
    let (x, y) = at;
    let (a, b) = rotation(angle_deg);
    let (xs, ys) = (&POINTS.0, &POINTS.1);
    let inside = x >= REACH && y >= REACH && x + REACH < width && (y + REACH + 1) * width <= blurred.len();
    // Arrays built by `from_fn`, each element written once (zeroing them first would cost as
    // much as the sampling).
    let samples: [u8; 512] = if inside {
        for (r, row) in patch.chunks_exact_mut(SIDE).take(SIDE).enumerate() {
            let start = (y + r - REACH) * width + x - REACH;
            row.copy_from_slice(&blurred[start..start + SIDE]);
        }
        let at: [u32; 512] = std::array::from_fn(|k| {
            let (dx, dy) = rotated(xs[k], ys[k], a, b);
            ((dy + REACH as i32) * SIDE as i32 + dx + REACH as i32) as u32
        });
        std::array::from_fn(|k| patch[at[k] as usize & (PATCH - 1)])
    } else {
        let w = width as i32;
        let offsets: [i32; 512] = std::array::from_fn(|k| {
            let (dx, dy) = rotated(xs[k], ys[k], a, b);
            dy * w + dx
        });
        let centre = (y * width + x) as isize;
        std::array::from_fn(|k| {
            let i = centre + offsets[k] as isize;
            if i >= 0 && (i as usize) < blurred.len() { blurred[i as usize] } else { 0 }
        })
    };
    // Bit k of byte i is pair 8i + k: "first point darker than the second"; 32 pairs a word.
    let (first, second) = samples.split_at(256);
    let mut descriptor = [0u8; 32];
    for ((bytes, p), q) in descriptor.chunks_exact_mut(8).zip(first.chunks_exact(64)).zip(second.chunks_exact(64)) {
        // 0xFF where the first is darker, then each byte's top bit gathered by a multiplication.
        let mut darker = [0u8; 64];
        for j in 0..64 {
            darker[j] = if p[j] < q[j] { 0xFF } else { 0 };
        }
        for (byte, word) in bytes.iter_mut().zip(darker.chunks_exact(8)) {
            let w = u64::from_le_bytes(word.try_into().unwrap_or([0; 8]));
            *byte = ((w & 0x8080_8080_8080_8080).wrapping_mul(0x0002_0408_1020_4081) >> 56) as u8;
        }
    }
    descriptor
}
}

/// `(cos, sin)` of `angle_deg` in `f32` as ORB-SLAM2 computes them for the pattern's rotation. A
/// rotated test point `(x, y)` samples pixel `(cvRound(x·cos − y·sin), cvRound(x·sin + y·cos))`
/// from the keypoint, each product rounded to `f32` before the sum.
pub fn rotation(angle_deg: f32) -> (f32, f32) {
    let angle = angle_deg * (std::f64::consts::PI / 180.0) as f32;
    (angle.cos(), angle.sin())
}

/// The pixel offset `(dx, dy)` of test point `(x, y)` rotated by `(cos, sin) = (a, b)`, as
/// ORB-SLAM2 rounds it (each product in `f32`, then `cvRound`).
#[inline(always)]
fn rotated(x: f32, y: f32, a: f32, b: f32) -> (i32, i32) {
    (round_even(x * a - y * b), round_even(x * b + y * a))
}

/// `cvRound` for `|x| < 2²²`: round half to even by the float adder itself. `x + 1.5·2²³` lies in
/// `[2²³, 2²⁴)`, where floats are the integers, so the sum is `x` rounded half to even and its
/// low mantissa bits are that integer: a bit cast and a subtraction, no float-to-int conversion
/// (which Rust saturates, one lane at a time) and no libm call.
#[inline(always)]
pub(crate) fn round_even(x: f32) -> i32 {
    const MAGIC: f32 = 12_582_912.0;
    (x + MAGIC).to_bits() as i32 - MAGIC.to_bits() as i32
}

/// Hamming distance between two descriptors (popcount over four `u64`).
#[inline]
pub fn distance(a: &Descriptor, b: &Descriptor) -> u32 {
    let mut d = 0;
    for k in 0..4 {
        let x = u64::from_le_bytes(a[8 * k..8 * k + 8].try_into().unwrap_or([0; 8]));
        let y = u64::from_le_bytes(b[8 * k..8 * k + 8].try_into().unwrap_or([0; 8]));
        d += (x ^ y).count_ones();
    }
    d
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distance_counts_bits() {
        let a = [0u8; 32];
        let mut b = [0u8; 32];
        assert_eq!(distance(&a, &b), 0);
        b[0] = 0b1011;
        b[31] = 0xFF;
        assert_eq!(distance(&a, &b), 11);
        assert_eq!(distance(&[0xFF; 32], &a), 256);
    }

    #[test]
    fn round_even_is_cv_round() {
        for (x, want) in
            [(0.5f32, 0), (1.5, 2), (2.5, 2), (-0.5, 0), (-1.5, -2), (3.49, 3), (-3.51, -4), (12.5, 12)]
        {
            assert_eq!(round_even(x), want, "{x}");
            assert_eq!(round_even(x), x.round_ties_even() as i32);
        }
    }

    #[test]
    fn rotation_by_360_degrees_changes_nothing() {
        let (w, h) = (64, 64);
        let image: Vec<u8> = (0..w * h).map(|i| ((i * 7919) % 251) as u8).collect();
        assert_eq!(compute(&image, w, 32, 32, 0.0), compute(&image, w, 32, 32, 360.0));
        assert_ne!(compute(&image, w, 32, 32, 0.0), compute(&image, w, 32, 32, 90.0));
    }
}
