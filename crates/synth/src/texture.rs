//! Mip-mapped gray textures sampled by physical size, so that a surface seen from far away is
//! averaged instead of aliased.

/// One mip level: `width × height` texels, row-major, quantized to 8 bits (value = texel · scale).
#[derive(Clone, Debug)]
struct Level {
    width: usize,
    height: usize,
    /// Texels per metre along u and v at this level.
    texels_per_m: (f32, f32),
    data: Vec<u8>,
}

/// A tiling texture covering `size_m` metres per tile, with its full mip chain.
#[derive(Clone, Debug)]
pub(crate) struct Texture {
    levels: Vec<Level>,
    /// Value of one quantization step: 8-bit texels keep the texture in cache.
    scale: f32,
    /// Mean texels per metre at level 0, for choosing the level.
    texels_per_m: f32,
}

impl Texture {
    /// Builds a texture of `width × height` texels (powers of two) covering `size_m` per tile, from
    /// `texel(x, y)` in gray levels.
    pub(crate) fn new(
        width: usize,
        height: usize,
        size_m: (f32, f32),
        texel: impl Fn(usize, usize) -> f32,
    ) -> Self {
        Self::with_contrast(width, height, size_m, 1.0, texel)
    }

    /// The same with the texels' deviations from their mean multiplied by `contrast` (clamped
    /// at black).
    pub(crate) fn with_contrast(
        width: usize,
        height: usize,
        size_m: (f32, f32),
        contrast: f32,
        texel: impl Fn(usize, usize) -> f32,
    ) -> Self {
        debug_assert!(width.is_power_of_two() && height.is_power_of_two());
        let mut values = Vec::with_capacity(width * height);
        for y in 0..height {
            for x in 0..width {
                values.push(texel(x, y).max(0.0));
            }
        }
        if contrast != 1.0 {
            let mean = values.iter().map(|&v| f64::from(v)).sum::<f64>() as f32 / values.len() as f32;
            for v in &mut values {
                *v = (mean + contrast * (*v - mean)).max(0.0);
            }
        }
        // Gray levels keep whole steps; factors around 1 (weathering, coverage, grit) spread their
        // range over the 256 steps.
        let max = values.iter().copied().fold(1e-6f32, f32::max);
        let scale = if max > 4.0 { 1.0 } else { max / 255.0 };
        let mut chain = vec![(width, height, values)];
        while let Some((w, h, last)) = chain.last() {
            if *w == 1 && *h == 1 {
                break;
            }
            let (nw, nh) = ((w / 2).max(1), (h / 2).max(1));
            let mut next = Vec::with_capacity(nw * nh);
            for y in 0..nh {
                for x in 0..nw {
                    let (x0, y0) = ((2 * x).min(w - 1), (2 * y).min(h - 1));
                    let (x1, y1) = ((2 * x + 1).min(w - 1), (2 * y + 1).min(h - 1));
                    let at = |xx: usize, yy: usize| last[yy * w + xx];
                    next.push(0.25 * (at(x0, y0) + at(x1, y0) + at(x0, y1) + at(x1, y1)));
                }
            }
            chain.push((nw, nh, next));
        }
        let per_m = (width as f32 / size_m.0, height as f32 / size_m.1);
        let levels = chain
            .into_iter()
            .map(|(w, h, values)| Level {
                width: w,
                height: h,
                texels_per_m: (per_m.0 * w as f32 / width as f32, per_m.1 * h as f32 / height as f32),
                data: values.iter().map(|v| (v / scale + 0.5).min(255.0) as u8).collect(),
            })
            .collect();
        Self { levels, scale, texels_per_m: 0.5 * (per_m.0 + per_m.1) }
    }

    /// The texture at `(u, v)` metres, averaged over a footprint of `footprint_m` metres
    /// (bilinear in the one or two nearest mip levels).
    #[inline]
    pub(crate) fn sample(&self, u_m: f32, v_m: f32, footprint_m: f32) -> f32 {
        let texels = footprint_m * self.texels_per_m;
        let lod = fast_log2(texels.max(1.0)).min((self.levels.len() - 1) as f32);
        let base = lod as usize;
        // "Brilinear": blend the two levels only in the middle half of each octave, which halves
        // the second lookups and looks the same.
        let fraction = ((lod - base as f32) * 2.0 - 0.5).clamp(0.0, 1.0);
        if fraction >= 1.0 && base + 1 < self.levels.len() {
            return self.bilinear(base + 1, u_m, v_m);
        }
        let a = self.bilinear(base, u_m, v_m);
        if fraction <= 0.0 || base + 1 >= self.levels.len() {
            return a;
        }
        a + (self.bilinear(base + 1, u_m, v_m) - a) * fraction
    }

    /// Bilinear at one mip level (clamped to the chain), for smooth low-frequency textures.
    pub(crate) fn sample_level(&self, u_m: f32, v_m: f32, level: usize) -> f32 {
        self.bilinear(level.min(self.levels.len() - 1), u_m, v_m)
    }

    #[inline]
    fn bilinear(&self, level: usize, u_m: f32, v_m: f32) -> f32 {
        let l = &self.levels[level];
        let x = u_m * l.texels_per_m.0 - 0.5;
        let y = v_m * l.texels_per_m.1 - 0.5;
        let (xi, yi) = (fast_floor(x), fast_floor(y));
        let (tx, ty) = (x - xi as f32, y - yi as f32);
        // Sizes are powers of two: wrapping is a mask.
        let (mx, my) = (l.width as i32 - 1, l.height as i32 - 1);
        let (x0, x1) = ((xi & mx) as usize, ((xi + 1) & mx) as usize);
        let (y0, y1) = ((yi & my) as usize * l.width, ((yi + 1) & my) as usize * l.width);
        let d = &l.data;
        let at = |i: usize| f32::from(d[i]);
        let top = at(y0 + x0) + (at(y0 + x1) - at(y0 + x0)) * tx;
        let bottom = at(y1 + x0) + (at(y1 + x1) - at(y1 + x0)) * tx;
        (top + (bottom - top) * ty) * self.scale
    }
}

/// A continuous, monotonic approximation of `log2(x)` for `x ≥ 1` (exact at powers of two,
/// piecewise linear between), without a libm call.
pub(crate) fn fast_log2(x: f32) -> f32 {
    let bits = x.to_bits();
    let exponent = ((bits >> 23) & 0xff) as i32 - 127;
    let mantissa = f32::from_bits((bits & 0x007f_ffff) | 0x3f80_0000);
    exponent as f32 + (mantissa - 1.0)
}

/// `x mod m` in `[0, m)` for `m > 0`, without a libm call.
pub(crate) fn wrap(x: f32, m: f32) -> f32 {
    x - fast_floor(x / m) as f32 * m
}

/// `floor` as an integer without a libm call (the baseline x86-64 target has no `roundps`); exact
/// for |x| < 2³¹.
pub(crate) fn fast_floor(x: f32) -> i32 {
    let i = x as i32;
    if (i as f32) > x { i - 1 } else { i }
}

/// Coverage in `[0, 1]` of a band `|x - centre| < half_width` for a pixel `footprint` wide: the
/// analytic anti-aliasing of painted lines and edges.
pub(crate) fn band(x: f32, centre: f32, half_width: f32, footprint: f32) -> f32 {
    let f = footprint.max(1e-4);
    ((half_width - (x - centre).abs()) / f + 0.5).clamp(0.0, 1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn far_samples_average_the_texture() {
        // A checkerboard of 1 cm squares: close up it is black or white, far away mid-gray.
        let t = Texture::new(64, 64, (0.64, 0.64), |x, y| if (x + y) % 2 == 0 { 0.0 } else { 255.0 });
        let near = t.sample(0.005, 0.005, 0.001);
        assert!(!(1.0..=254.0).contains(&near), "{near}");
        let far = t.sample(0.3, 0.2, 0.5);
        assert!((far - 127.5).abs() <= 1.0, "{far}");
        // Tiles wrap.
        assert!((t.sample(0.105, 0.0, 0.001) - t.sample(0.745, 0.0, 0.001)).abs() < 1e-3);
    }

    #[test]
    fn band_coverage() {
        assert_eq!(band(0.0, 0.0, 0.1, 0.01), 1.0);
        assert_eq!(band(1.0, 0.0, 0.1, 0.01), 0.0);
        assert!((band(0.1, 0.0, 0.1, 0.02) - 0.5).abs() < 1e-6);
    }
}
