//! Deterministic randomness: a seeded generator and stateless hashes, so that the same seed gives
//! the same world and the same pixels whatever the thread count.

/// SplitMix64: tiny, fast, and good enough for scene layout and sensor noise.
#[derive(Clone, Debug)]
pub(crate) struct Rng(u64);

impl Rng {
    pub(crate) fn new(seed: u64) -> Self {
        Self(seed ^ 0x9E37_79B9_7F4A_7C15)
    }

    pub(crate) fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        mix(self.0)
    }

    /// Uniform in `[0, 1)`.
    pub(crate) fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in `[lo, hi)`.
    pub(crate) fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }

    /// `true` with probability `p`.
    pub(crate) fn chance(&mut self, p: f64) -> bool {
        self.unit() < p
    }
}

/// The SplitMix64 finalizer: a bijective 64-bit mix.
pub(crate) fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A hash of several integers, for stateless per-cell and per-row randomness.
pub(crate) fn hash(parts: &[u64]) -> u64 {
    parts.iter().fold(0x243F_6A88_85A3_08D3, |h, &p| mix(h ^ p.wrapping_mul(0x9E37_79B9_7F4A_7C15)))
}

/// Uniform `[0, 1)` from a hash.
pub(crate) fn hash_unit(parts: &[u64]) -> f32 {
    (hash(parts) >> 40) as f32 * (1.0 / (1u64 << 24) as f32)
}

/// Smooth value noise in `[0, 1]` on a lattice of period 1, wrapping every `period` cells so that
/// textures tile seamlessly.
pub(crate) fn value_noise(seed: u64, x: f32, y: f32, period: u32) -> f32 {
    let (xf, yf) = (crate::texture::fast_floor(x) as f32, crate::texture::fast_floor(y) as f32);
    let (tx, ty) = (x - xf, y - yf);
    let (sx, sy) = (tx * tx * (3.0 - 2.0 * tx), ty * ty * (3.0 - 2.0 * ty));
    let p = i64::from(period.max(1));
    let cell = |i: f32, j: f32| {
        let (i, j) = ((i as i64).rem_euclid(p) as u64, (j as i64).rem_euclid(p) as u64);
        hash_unit(&[seed, i, j])
    };
    let a = cell(xf, yf);
    let b = cell(xf + 1.0, yf);
    let c = cell(xf, yf + 1.0);
    let d = cell(xf + 1.0, yf + 1.0);
    let top = a + (b - a) * sx;
    let bottom = c + (d - c) * sx;
    top + (bottom - top) * sy
}

/// Fractal (multi-octave) value noise in about `[0, 1]`: `octaves` octaves from a base period of
/// `base_period` cells over the unit square (so it tiles), each half the amplitude of the last.
pub(crate) fn fbm(seed: u64, u: f32, v: f32, base_period: u32, octaves: u32) -> f32 {
    let (mut sum, mut amplitude, mut norm) = (0.0, 1.0, 0.0);
    let mut period = base_period;
    for octave in 0..octaves {
        let f = period as f32;
        sum += amplitude * value_noise(seed.wrapping_add(u64::from(octave) * 7919), u * f, v * f, period);
        norm += amplitude;
        amplitude *= 0.5;
        period *= 2;
    }
    sum / norm
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn generator_is_deterministic_and_uniform_enough() {
        let mut a = Rng::new(7);
        let mut b = Rng::new(7);
        let xs: Vec<f64> = (0..10_000).map(|_| a.unit()).collect();
        assert!(xs.iter().zip((0..10_000).map(|_| b.unit())).all(|(x, y)| *x == y));
        let mean = xs.iter().sum::<f64>() / xs.len() as f64;
        assert!((mean - 0.5).abs() < 0.01);
        assert_ne!(Rng::new(8).unit(), Rng::new(7).unit());
    }

    #[test]
    fn noise_tiles_and_stays_in_range() {
        for i in 0..50 {
            let (u, v) = (i as f32 * 0.037, i as f32 * 0.061);
            let n = fbm(3, u, v, 4, 5);
            assert!((0.0..=1.0).contains(&n));
            assert!((fbm(3, u + 1.0, v, 4, 5) - n).abs() < 1e-4, "tiles in u");
            assert!((fbm(3, u, v + 1.0, 4, 5) - n).abs() < 1e-4, "tiles in v");
        }
    }
}
