/// The extractor's parameters, as ORB-SLAM2's `ORBextractor.*` settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OrbParams {
    /// Features per image over all levels (`nFeatures`).
    pub n_features: usize,
    /// Scale between consecutive levels (`scaleFactor`), in `(1, 4)`.
    pub scale_factor: f32,
    /// Number of pyramid levels (`nLevels`), `1..=32`.
    pub n_levels: usize,
    /// FAST threshold tried first in every cell (`iniThFAST`).
    pub ini_th_fast: u8,
    /// FAST threshold where the first finds nothing (`minThFAST`).
    pub min_th_fast: u8,
}

impl Default for OrbParams {
    /// ORB-SLAM2's KITTI values: 2000 features, scale 1.2, 8 levels, FAST 20/7.
    fn default() -> Self {
        Self { n_features: 2000, scale_factor: 1.2, n_levels: 8, ini_th_fast: 20, min_th_fast: 7 }
    }
}

/// Why parameters are unusable.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("invalid ORB parameters: {0}")]
pub struct ParamsError(pub String);

impl OrbParams {
    /// Checks the ranges the extractor relies on.
    pub fn validate(&self) -> Result<(), ParamsError> {
        let problem = if self.n_features == 0 {
            "n_features must be positive"
        } else if !(self.scale_factor > 1.0 && self.scale_factor < 4.0) {
            "scale_factor must be in (1, 4)"
        } else if !(1..=32).contains(&self.n_levels) {
            "n_levels must be in 1..=32"
        } else if self.min_th_fast == 0 || self.min_th_fast > self.ini_th_fast {
            "min_th_fast must be positive and at most ini_th_fast"
        } else {
            return Ok(());
        };
        Err(ParamsError(problem.to_string()))
    }

    /// Scale of each level relative to level 0 (`1, s, s², …`), in `f32` as ORB-SLAM2 computes it.
    pub fn scales(&self) -> Vec<f32> {
        let mut scales = vec![1.0f32; self.n_levels];
        for i in 1..self.n_levels {
            scales[i] = scales[i - 1] * self.scale_factor;
        }
        scales
    }

    /// Features wanted per level: the geometric series `n (1 - 1/s) / (1 - (1/s)^L)`, each level
    /// rounded, the last level taking the remainder (2000 → 434, 362, 302, 251, 209, 175, 145, 122).
    pub fn features_per_level(&self) -> Vec<usize> {
        let factor = 1.0 / self.scale_factor;
        let mut desired = self.n_features as f32 * (1.0 - factor) / (1.0 - factor.powi(self.n_levels as i32));
        let mut out = Vec::with_capacity(self.n_levels);
        let mut sum = 0usize;
        for _ in 0..self.n_levels - 1 {
            let n = desired.round_ties_even().max(0.0) as usize;
            out.push(n);
            sum += n;
            desired *= factor;
        }
        out.push(self.n_features.saturating_sub(sum));
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kitti_features_per_level() {
        assert_eq!(OrbParams::default().features_per_level(), vec![434, 362, 302, 251, 209, 175, 145, 122]);
        let scales = OrbParams::default().scales();
        assert!((scales[7] - 1.2f32.powi(7)).abs() < 1e-5);
    }

    #[test]
    fn validation() {
        assert!(OrbParams::default().validate().is_ok());
        for bad in [
            OrbParams { n_features: 0, ..Default::default() },
            OrbParams { scale_factor: 1.0, ..Default::default() },
            OrbParams { n_levels: 0, ..Default::default() },
            OrbParams { min_th_fast: 30, ..Default::default() },
        ] {
            assert!(bad.validate().is_err(), "{bad:?}");
        }
    }
}
