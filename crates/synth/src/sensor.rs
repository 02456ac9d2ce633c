//! The camera sensor: exposure drift, vignetting and noise, deterministic per frame and camera.

use dataset_io::GrayImage;

use crate::render::View;
use crate::rng::{Rng, hash};

/// How the sensor turns scene brightness into 8-bit pixels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SensorModel {
    /// Standard deviation of the read noise, gray levels.
    pub read_noise: f32,
    /// Shot noise: standard deviation `shot_noise · sqrt(level)`, gray levels.
    pub shot_noise: f32,
    /// Brightness lost in the image corners by vignetting, fraction (0 = none).
    pub vignetting: f32,
    /// Amplitude of the slow exposure drift, fraction of the gain (0 = none).
    pub exposure_drift: f32,
    /// Period of the exposure drift, seconds.
    pub exposure_period_s: f64,
}

impl Default for SensorModel {
    /// A clean automotive camera: about 1.5 gray levels of noise, 25% corner vignetting, ±6%
    /// exposure drift over 45 s.
    fn default() -> Self {
        Self {
            read_noise: 1.0,
            shot_noise: 0.1,
            vignetting: 0.25,
            exposure_drift: 0.06,
            exposure_period_s: 45.0,
        }
    }
}

impl SensorModel {
    /// An ideal sensor: pixels are the rounded scene brightness.
    pub fn ideal() -> Self {
        Self {
            read_noise: 0.0,
            shot_noise: 0.0,
            vignetting: 0.0,
            exposure_drift: 0.0,
            exposure_period_s: 45.0,
        }
    }

    /// Exposes a view taken at `time_s`; `noise_seed` makes the noise of each frame and camera
    /// differ and repeat exactly.
    pub fn expose(&self, view: &View, cx: f64, cy: f64, time_s: f64, noise_seed: u64) -> GrayImage {
        let (w, h) = (view.width as usize, view.height as usize);
        let gain = 1.0
            + self.exposure_drift * (std::f64::consts::TAU * time_s / self.exposure_period_s).sin() as f32;
        let (cx, cy) = (cx as f32, cy as f32);
        let r_max2 = cx.max(w as f32 - cx).powi(2) + cy.max(h as f32 - cy).powi(2);
        let noisy = self.read_noise > 0.0 || self.shot_noise > 0.0;
        let mut pixels = vec![0u8; w * h];
        for y in 0..h {
            let mut rng = Rng::new(hash(&[noise_seed, y as u64]));
            let dy2 = (y as f32 - cy).powi(2);
            for x in 0..w {
                let r2 = ((x as f32 - cx).powi(2) + dy2) / r_max2;
                let mut v = view.radiance[y * w + x] * gain * (1.0 - self.vignetting * r2);
                if noisy {
                    // Sum of three 21-bit uniforms from one draw: a cheap, bounded stand-in for a
                    // Gaussian of unit variance.
                    let r = rng.next_u64();
                    let mask = (1u64 << 21) - 1;
                    let sum = ((r & mask) + ((r >> 21) & mask) + ((r >> 42) & mask)) as f32;
                    let g = 2.0 * (sum * (1.0 / (1u64 << 21) as f32) - 1.5);
                    v += g * (self.read_noise + self.shot_noise * v.max(0.0).sqrt());
                }
                pixels[y * w + x] = (v + 0.5).clamp(0.0, 255.0) as u8;
            }
        }
        GrayImage::from_raw(view.width, view.height, pixels)
            .unwrap_or_else(|| unreachable!("buffer sized w·h"))
    }
}
