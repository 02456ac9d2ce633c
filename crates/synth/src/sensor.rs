//! The camera sensor: exposure (drift, or auto-exposure that follows the scene with a lag), motion
//! blur over the exposure time, an optional rolling shutter, vignetting and noise, deterministic
//! per frame and camera.

use dataset_io::GrayImage;

use crate::render::View;
use crate::rng::{Rng, hash};

/// How the sensor turns scene brightness into 8-bit pixels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SensorModel {
    /// Standard deviation of the read noise at unit gain, gray levels.
    pub read_noise: f32,
    /// Shot noise: standard deviation `shot_noise · sqrt(level)` at unit gain, gray levels.
    pub shot_noise: f32,
    /// Brightness lost in the image corners by vignetting, fraction (0 = none).
    pub vignetting: f32,
    /// Amplitude of the slow exposure drift, fraction of the gain (0 = none).
    pub exposure_drift: f32,
    /// Period of the exposure drift, seconds.
    pub exposure_period_s: f64,
    /// Gain that follows the scene's brightness with a lag; `None`: unit gain (with the drift).
    pub auto_exposure: Option<AutoExposure>,
    /// Exposure time, milliseconds: each pixel integrates the scene over this time around the
    /// frame's timestamp, which blurs whatever moves in the image. 0: an instantaneous exposure.
    pub exposure_ms: f64,
    /// Rolling shutter: the time from the first row's exposure to the last row's, milliseconds
    /// (the middle row is exposed at the frame's timestamp). 0: a global shutter, as KITTI's.
    pub readout_ms: f64,
}

/// An auto-exposure loop: after each frame the gain moves part of the way toward the gain that
/// would have brought that frame's brightness to the target, so a sudden change (a tunnel) is
/// under- or over-exposed for a few frames.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AutoExposure {
    /// Brightness the loop aims for: the geometric mean of the exposed image, gray levels.
    pub target_gray: f32,
    /// Fraction of the remaining (logarithmic) error corrected per frame, in `(0, 1]`.
    pub response: f32,
    /// Largest change of the gain in one frame, as a factor (≥ 1).
    pub max_step: f32,
    /// Range of the gain.
    pub gain_range: (f32, f32),
}

impl Default for AutoExposure {
    /// A loop that corrects a third of the error a frame, at most 30 % a frame: a tenfold drop in
    /// light takes about ten frames (one second at 10 Hz) to recover.
    fn default() -> Self {
        Self { target_gray: 80.0, response: 0.35, max_step: 1.3, gain_range: (0.1, 8.0) }
    }
}

impl AutoExposure {
    /// The gain of every frame from each frame's metered scene brightness (geometric mean of the
    /// radiance, gray levels at unit gain): the first frame is exposed right, each later one with
    /// the gain the loop reached after the frame before it.
    pub fn schedule(&self, metered: &[f32]) -> Vec<f32> {
        let (lo, hi) = self.gain_range;
        let ideal = |m: f32| (self.target_gray / m.max(1e-3)).clamp(lo, hi);
        let mut gains = Vec::with_capacity(metered.len());
        let Some(&first) = metered.first() else { return gains };
        let mut gain = ideal(first);
        for &m in metered {
            gains.push(gain);
            let error = (ideal(m) / gain).ln();
            let step = (self.response * error).clamp(-self.max_step.ln(), self.max_step.ln());
            gain = (gain * step.exp()).clamp(lo, hi);
        }
        gains
    }
}

impl Default for SensorModel {
    /// A clean automotive camera: about 1.5 gray levels of noise, 25% corner vignetting, ±6%
    /// exposure drift over 45 s, global shutter, instantaneous exposure.
    fn default() -> Self {
        Self {
            read_noise: 1.0,
            shot_noise: 0.1,
            vignetting: 0.25,
            exposure_drift: 0.06,
            exposure_period_s: 45.0,
            auto_exposure: None,
            exposure_ms: 0.0,
            readout_ms: 0.0,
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
            auto_exposure: None,
            exposure_ms: 0.0,
            readout_ms: 0.0,
        }
    }

    /// Whether exposing needs the image motion of every pixel ([`View::motion`]).
    pub fn needs_motion(&self) -> bool {
        self.exposure_ms > 0.0 || self.readout_ms > 0.0
    }

    /// Exposes a view taken at `time_s` with the auto-exposure's gain `auto_gain` (1 without
    /// auto-exposure); `noise_seed` makes the noise of each frame and camera differ and repeat
    /// exactly. The noise grows with the auto-exposure's gain above one, as an amplifier's does.
    pub fn expose(
        &self,
        view: &View,
        cx: f64,
        cy: f64,
        time_s: f64,
        auto_gain: f32,
        noise_seed: u64,
    ) -> GrayImage {
        let (w, h) = (view.width as usize, view.height as usize);
        let blurred;
        let radiance = match (&view.motion, self.needs_motion()) {
            (Some(motion), true) => {
                blurred = integrate_exposure(view, motion, self.exposure_ms * 1e-3, self.readout_ms * 1e-3);
                &blurred
            }
            _ => &view.radiance,
        };
        let gain = auto_gain
            * (1.0
                + self.exposure_drift
                    * (std::f64::consts::TAU * time_s / self.exposure_period_s).sin() as f32);
        let amplifier = auto_gain.max(1.0);
        let read_noise = self.read_noise * amplifier;
        let (cx, cy) = (cx as f32, cy as f32);
        let r_max2 = cx.max(w as f32 - cx).powi(2) + cy.max(h as f32 - cy).powi(2);
        let noisy = self.read_noise > 0.0 || self.shot_noise > 0.0;
        let mut pixels = vec![0u8; w * h];
        for (y, (row_in, row_out)) in radiance.chunks_exact(w).zip(pixels.chunks_exact_mut(w)).enumerate() {
            let mut rng = Rng::new(hash(&[noise_seed, y as u64]));
            let dy2 = (y as f32 - cy).powi(2);
            for (x, (&radiance, out)) in row_in.iter().zip(row_out).enumerate() {
                let r2 = ((x as f32 - cx).powi(2) + dy2) / r_max2;
                let mut v = radiance * gain * (1.0 - self.vignetting * r2);
                if noisy {
                    // Sum of three 21-bit uniforms from one draw: a cheap, bounded stand-in for a
                    // Gaussian of unit variance.
                    let r = rng.next_u64();
                    let mask = (1u64 << 21) - 1;
                    let sum = ((r & mask) + ((r >> 21) & mask) + ((r >> 42) & mask)) as f32;
                    let g = 2.0 * (sum * (1.0 / (1u64 << 21) as f32) - 1.5);
                    v += g * (read_noise + self.shot_noise * (v.max(0.0) * amplifier).sqrt());
                }
                *out = (v + 0.5).clamp(0.0, 255.0) as u8;
            }
        }
        GrayImage::from_raw(view.width, view.height, pixels)
            .unwrap_or_else(|| unreachable!("buffer sized w·h"))
    }
}

/// Most samples along one pixel's path during the exposure.
const MAX_BLUR_SAMPLES: usize = 24;

/// The radiance each pixel integrates over the exposure: the sharp image sampled along the
/// pixel's image motion (`motion`, pixels per second) over `exposure_s` seconds, centred on the
/// row's capture time (`readout_s` from the top row to the bottom one, the middle row at the
/// frame's time), a sample per pixel of the streak. The motion of the point a pixel sees stands
/// for the motion of the points that cross it, which holds away from occlusion edges.
fn integrate_exposure(view: &View, motion: &[[f32; 2]], exposure_s: f64, readout_s: f64) -> Vec<f32> {
    let (w, h) = (view.width as usize, view.height as usize);
    let sharp = &view.radiance;
    let (x_max, y_max) = ((w - 1) as f32, (h - 1) as f32);
    let sample = |x: f32, y: f32| {
        let (x, y) = (x.clamp(0.0, x_max), y.clamp(0.0, y_max));
        let (x0, y0) = (x as usize, y as usize);
        let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
        let (tx, ty) = (x - x0 as f32, y - y0 as f32);
        let (a, b) = (sharp[y0 * w + x0], sharp[y0 * w + x1]);
        let (c, d) = (sharp[y1 * w + x0], sharp[y1 * w + x1]);
        let top = a + (b - a) * tx;
        top + (c + (d - c) * tx - top) * ty
    };
    // Inside the image: the four texels without clamping.
    let interior = |x: f32, y: f32| {
        let (x0, y0) = (x as usize, y as usize);
        let (tx, ty) = (x - x0 as f32, y - y0 as f32);
        let i = y0 * w + x0;
        let (a, b, c, d) = (sharp[i], sharp[i + 1], sharp[i + w], sharp[i + w + 1]);
        let top = a + (b - a) * tx;
        top + (c + (d - c) * tx - top) * ty
    };
    let exposure = exposure_s as f32;
    let mut out = vec![0.0f32; w * h];
    for y in 0..h {
        let row_time = (readout_s * ((y as f64 + 0.5) / h as f64 - 0.5)) as f32;
        for x in 0..w {
            let i = y * w + x;
            let [vx, vy] = motion[i];
            let streak = (vx.abs() + vy.abs()) * exposure;
            // A streak under half a pixel is within the pixel's own width, and the sky is even:
            // both left sharp.
            if (streak < 0.5 && row_time == 0.0) || view.depth_m[i] == 0.0 {
                out[i] = sharp[i];
                continue;
            }
            // Samples at most a pixel apart, each bilinear: a box filter along the streak.
            let samples = (streak.ceil() as usize).clamp(2, MAX_BLUR_SAMPLES);
            let (fx, fy) = (x as f32, y as f32);
            let (first, last) = (row_time - 0.5 * exposure, row_time + 0.5 * exposure);
            let ends = [(fx - vx * first, fy - vy * first), (fx - vx * last, fy - vy * last)];
            let inside = ends.iter().all(|&(sx, sy)| sx >= 0.0 && sy >= 0.0 && sx < x_max && sy < y_max);
            let mut sum = 0.0;
            for k in 0..samples {
                let dt = row_time + exposure * ((k as f32 + 0.5) / samples as f32 - 0.5);
                let (sx, sy) = (fx - vx * dt, fy - vy * dt);
                sum += if inside { interior(sx, sy) } else { sample(sx, sy) };
            }
            out[i] = sum / samples as f32;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn auto_exposure_follows_a_drop_in_light_with_a_bounded_lag() {
        let auto = AutoExposure::default();
        // Ten frames of daylight, then a tunnel ten times darker, then daylight again.
        let metered: Vec<f32> = (0..60).map(|i| if (10..35).contains(&i) { 10.0 } else { 100.0 }).collect();
        let gains = auto.schedule(&metered);
        let exposed = |i: usize| metered[i] * gains[i];
        assert!((exposed(5) - auto.target_gray).abs() < 1e-3, "exposed right from the start");
        // The first frame in the dark is exposed as daylight was: ten times too dark.
        assert!(exposed(10) < 0.11 * auto.target_gray);
        // The gain rises by at most 30 % a frame, and the image is right again in a second or so.
        for i in 11..35 {
            assert!(gains[i] / gains[i - 1] <= auto.max_step * (1.0 + 1e-6));
        }
        assert!(exposed(16) < 0.8 * auto.target_gray, "not at once: {}", exposed(16));
        assert!((exposed(22) / auto.target_gray - 1.0).abs() < 0.1, "recovered: {}", exposed(22));
        // Out of the tunnel: over-exposed at first, then right again.
        assert!(exposed(35) > 5.0 * auto.target_gray);
        assert!((exposed(59) / auto.target_gray - 1.0).abs() < 0.05);
    }
}
