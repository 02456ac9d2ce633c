//! The procedural textures of the street world, generated once per seed.
//!
//! Every texture is multi-scale on purpose: structure from metres (windows, doors, pavers, patches)
//! down to centimetres (bricks, grain), so that FAST finds corners at every pyramid level.

use crate::foliage::Leaves;
use crate::options::WorldOptions;
use crate::photo::PhotoTile;
use crate::rng::{Rng, fbm, hash_unit};
use crate::texture::Texture;

/// A facade style: one tile per floor bay for upper floors and one for the ground floor.
pub(crate) struct FacadeStyle {
    pub(crate) upper: Texture,
    pub(crate) ground: Texture,
    /// Width of one bay (window spacing), metres.
    pub(crate) bay_m: f32,
    /// Height of one floor, metres.
    pub(crate) floor_m: f32,
    /// The window of an upper-floor bay: `(x0, x1)` across the bay and `(bottom, top)` above the
    /// floor, metres.
    pub(crate) window: [f32; 4],
}

/// All textures of a world.
pub(crate) struct Palette {
    pub(crate) facades: Vec<FacadeStyle>,
    pub(crate) asphalt: Texture,
    pub(crate) sidewalk: Texture,
    pub(crate) grass: Texture,
    /// Large-scale dirt and weathering, a brightness factor around 1.
    pub(crate) grime: Texture,
    pub(crate) canopy: Texture,
    /// The leaves of crowns and hedges, with their coverage (foliage).
    pub(crate) leaves: Option<Leaves>,
    /// The stones of asphalt and pavers, a brightness factor around 1 (rough surfaces).
    pub(crate) grit: Option<Texture>,
}

/// How much rougher the textures of a rough world are: the deviations of their texels from the
/// texture's mean, multiplied.
const ROUGH_CONTRAST: f32 = 2.0;

/// Facade styles of a clean world.
pub(crate) const FACADE_STYLES: usize = 8;
/// Facade styles of a world without exact repeats: one per building, as far as they go, and
/// each window varies on top.
pub(crate) const UNIQUE_FACADE_STYLES: usize = 48;

fn rect(x: f32, y: f32, x0: f32, y0: f32, x1: f32, y1: f32) -> bool {
    x >= x0 && x < x1 && y >= y0 && y < y1
}

fn facade_tile(
    seed: u64,
    style: &StyleParams,
    ground_floor: bool,
    photo: Option<&PhotoTile>,
    contrast: f32,
) -> Texture {
    let (bay, floor) = (style.bay_m, style.floor_m);
    Texture::with_contrast(256, 256, (bay, floor), contrast, |tx, ty| {
        // (x, y) in metres inside the bay; y grows downward from the top of the floor.
        let x = (tx as f32 + 0.5) / 256.0 * bay;
        let y = (ty as f32 + 0.5) / 256.0 * floor;
        let up = floor - y;
        let (u, v) = (tx as f32 / 256.0, ty as f32 / 256.0);
        let grain = 10.0 * (hash_unit(&[seed, 11, tx as u64, ty as u64]) - 0.5);
        let mut wall = match photo {
            // The photograph as it is: its statistics are the wall's.
            Some(tile) => {
                let (w, h) = tile.size();
                tile.texel(tx * w / 256, ty * h / 256)
            }
            None => style.wall + 26.0 * (fbm(seed ^ 0x51, u, v, 8, 5) - 0.5) + grain,
        };
        if style.brick && photo.is_none() {
            let course = 0.075;
            let row = (up / course).floor();
            let offset = if row as i64 % 2 == 0 { 0.0 } else { 0.125 };
            let in_row = up - row * course;
            let in_brick = (x + offset).rem_euclid(0.25);
            if in_row < 0.012 || in_brick < 0.012 {
                wall -= 28.0;
            } else {
                wall += 14.0 * (hash_unit(&[seed, 12, row as u64, ((x + offset) / 0.25) as u64]) - 0.5);
            }
        }
        // A horizontal band (floor slab) at the bottom of each floor.
        if up < 0.18 {
            wall = style.wall + 35.0 + grain;
        }
        let cx = 0.5 * bay;
        if ground_floor {
            if style.shop {
                let (x0, x1, y0, y1) = (0.06 * bay, 0.94 * bay, 0.35, 2.7);
                if rect(x, up, x0 - 0.06, y0 - 0.06, x1 + 0.06, y1 + 0.06) && !rect(x, up, x0, y0, x1, y1) {
                    return style.frame;
                }
                if rect(x, up, x0, y0, x1, y1) {
                    let reflection = 40.0 * fbm(seed ^ 0x77, u, v, 2, 3);
                    let mullion = ((x - x0) / ((x1 - x0) / 3.0)).fract() < 0.03;
                    return if mullion { style.frame } else { style.glass + reflection + grain * 0.5 };
                }
            } else {
                let (x0, x1) = (cx - 0.55, cx + 0.55);
                if rect(x, up, x0 - 0.08, 0.0, x1 + 0.08, 2.35) && !rect(x, up, x0, 0.0, x1, 2.27) {
                    return style.frame;
                }
                if rect(x, up, x0, 0.0, x1, 2.27) {
                    let panel = ((up / 0.55).fract() < 0.05) || ((x - x0) / 0.55).fract() < 0.05;
                    return style.door + if panel { -25.0 } else { 0.0 } + grain;
                }
            }
            return wall.clamp(0.0, 255.0);
        }
        let half = 0.5 * style.window_width;
        let (x0, x1) = (cx - half, cx + half);
        let (y0, y1) = (style.window_bottom, style.window_top);
        if rect(x, up, x0 - 0.1, y0 - 0.12, x1 + 0.1, y0) {
            return style.frame + 10.0; // sill
        }
        if rect(x, up, x0 - 0.06, y0, x1 + 0.06, y1 + 0.06) && !rect(x, up, x0, y0, x1, y1) {
            return style.frame;
        }
        if rect(x, up, x0, y0, x1, y1) {
            let mullion =
                style.mullion && ((x - cx).abs() < 0.03 || (up - (y0 + 0.62 * (y1 - y0))).abs() < 0.03);
            if mullion {
                return style.frame;
            }
            let reflection = 55.0 * fbm(seed ^ 0x99, u, v, 2, 3);
            let curtain = if style.curtains && (x - x0) < 0.25 * (x1 - x0) { 60.0 } else { 0.0 };
            return (style.glass + reflection + curtain + grain * 0.4).clamp(0.0, 255.0);
        }
        if style.shutters
            && (rect(x, up, x0 - 0.45, y0, x0 - 0.08, y1) || rect(x, up, x1 + 0.08, y0, x1 + 0.45, y1))
        {
            let slat = ((up - y0) / 0.06).fract() < 0.3;
            return style.frame - 40.0 + if slat { -20.0 } else { 0.0 };
        }
        wall.clamp(0.0, 255.0)
    })
}

struct StyleParams {
    bay_m: f32,
    floor_m: f32,
    wall: f32,
    brick: bool,
    frame: f32,
    glass: f32,
    door: f32,
    window_width: f32,
    window_bottom: f32,
    window_top: f32,
    mullion: bool,
    curtains: bool,
    shutters: bool,
    shop: bool,
}

impl StyleParams {
    fn random(rng: &mut Rng) -> Self {
        let bay_m = rng.range(2.6, 4.0) as f32;
        let floor_m = rng.range(2.9, 3.6) as f32;
        let wall = rng.range(75.0, 185.0) as f32;
        let frame = if wall > 130.0 { rng.range(40.0, 90.0) } else { rng.range(170.0, 235.0) } as f32;
        Self {
            bay_m,
            floor_m,
            wall,
            brick: rng.chance(0.4),
            frame,
            glass: rng.range(20.0, 60.0) as f32,
            door: rng.range(35.0, 120.0) as f32,
            window_width: (bay_m * rng.range(0.38, 0.6) as f32).min(bay_m - 1.0),
            window_bottom: rng.range(0.8, 1.05) as f32,
            window_top: (floor_m - rng.range(0.35, 0.6) as f32).max(2.0),
            mullion: rng.chance(0.6),
            curtains: rng.chance(0.4),
            shutters: rng.chance(0.3),
            shop: rng.chance(0.5),
        }
    }
}

/// A texture of `size_m` metres from a photo tile, texel for texel.
fn photo_texture(tile: &PhotoTile, size_m: (f32, f32)) -> Texture {
    let (w, h) = tile.size();
    Texture::new(w, h, size_m, |x, y| tile.texel(x, y))
}

impl Palette {
    pub(crate) fn new(seed: u64, options: &WorldOptions) -> Self {
        let mut rng = Rng::new(seed ^ 0x7E47_0125);
        let photos = options.photo_textures.as_deref();
        // Photographs keep their own contrast.
        let contrast = if options.rough && photos.is_none() { ROUGH_CONTRAST } else { 1.0 };
        let styles = if options.unique { UNIQUE_FACADE_STYLES } else { FACADE_STYLES };
        let params: Vec<StyleParams> = (0..styles).map(|_| StyleParams::random(&mut rng)).collect();
        let facades = crate::parallel::map(styles, |i| {
            let params = &params[i];
            let s = seed.wrapping_add(1000 + i as u64);
            let photo = photos.map(|p| p.facade(i));
            FacadeStyle {
                upper: facade_tile(s, params, false, photo, contrast),
                ground: facade_tile(s ^ 0x5A5A, params, true, photo, contrast),
                bay_m: params.bay_m,
                floor_m: params.floor_m,
                window: [
                    0.5 * params.bay_m - 0.5 * params.window_width,
                    0.5 * params.bay_m + 0.5 * params.window_width,
                    params.window_bottom,
                    params.window_top,
                ],
            }
        });
        let asphalt = match photos {
            Some(p) => photo_texture(p.road(seed), (6.0, 3.0)),
            None => Texture::with_contrast(512, 512, (6.0, 6.0), contrast, |x, y| {
                let (u, v) = (x as f32 / 512.0, y as f32 / 512.0);
                let grain = 22.0 * (hash_unit(&[seed, 21, x as u64, y as u64]) - 0.5);
                let mottle = 30.0 * (fbm(seed ^ 0x21, u, v, 6, 5) - 0.5);
                let patch = fbm(seed ^ 0x22, u, v, 2, 3);
                let crack = (fbm(seed ^ 0x23, u, v, 3, 4) - 0.5).abs() < 0.0025;
                let tone = if patch > 0.64 {
                    10.0
                } else if patch < 0.3 {
                    -7.0
                } else {
                    0.0
                };
                if crack { 62.0 + grain } else { 92.0 + grain + mottle + tone }
            }),
        };
        let sidewalk = Texture::with_contrast(256, 256, (3.0, 3.0), contrast, |x, y| {
            let (mx, my) = ((x as f32 + 0.5) / 256.0 * 3.0, (y as f32 + 0.5) / 256.0 * 3.0);
            let (px, py) = ((mx / 0.5).floor(), (my / 0.5).floor());
            let joint = mx - px * 0.5 < 0.015 || my - py * 0.5 < 0.015;
            let paver = 30.0 * (hash_unit(&[seed, 31, px as u64, py as u64]) - 0.5);
            let grain = 14.0 * (hash_unit(&[seed, 32, x as u64, y as u64]) - 0.5);
            if joint { 70.0 + grain } else { 150.0 + paver + grain }
        });
        let grass = match photos {
            Some(p) => photo_texture(p.vegetation(0), (4.0, 4.0)),
            None => Texture::with_contrast(256, 256, (4.0, 4.0), contrast, |x, y| {
                let (u, v) = (x as f32 / 256.0, y as f32 / 256.0);
                let blades = 40.0 * (hash_unit(&[seed, 41, x as u64, y as u64]) - 0.5);
                let clumps = 60.0 * (fbm(seed ^ 0x41, u, v, 8, 4) - 0.5);
                85.0 + blades + clumps
            }),
        };
        let grime = Texture::new(256, 256, (24.0, 24.0), |x, y| {
            let (u, v) = (x as f32 / 256.0, y as f32 / 256.0);
            0.72 + 0.5 * fbm(seed ^ 0x51, u, v, 3, 5)
        });
        let canopy = Texture::with_contrast(256, 256, (2.0, 2.0), contrast, |x, y| {
            let (u, v) = (x as f32 / 256.0, y as f32 / 256.0);
            let leaves = fbm(seed ^ 0x61, u, v, 24, 3);
            let shade = 50.0 * (fbm(seed ^ 0x62, u, v, 3, 3) - 0.5);
            (if leaves > 0.52 { 115.0 } else { 45.0 })
                + shade
                + 15.0 * (hash_unit(&[seed, 63, x as u64, y as u64]) - 0.5)
        });
        let leaves = options.foliage.then(|| {
            let tint = photos.map(|p| photo_texture(p.vegetation(1), (1.0, 1.0)));
            Leaves::new(seed, tint.as_ref(), contrast)
        });
        let grit = options.rough.then(|| grit(seed));
        Self { facades, asphalt, sidewalk, grass, grime, canopy, leaves, grit }
    }
}

/// Side of the grit tile, metres (not a divisor of the asphalt's 6 m, so the two do not repeat
/// together for a long way).
const GRIT_TILE_M: f32 = 2.37;

/// Stones of 8–22 mm in a darker binder, each its own tone: the contrast a real road shows up
/// close, as a factor around 1.
fn grit(seed: u64) -> Texture {
    const TEXELS: usize = 512;
    let mut rng = Rng::new(seed ^ 0x6217);
    let per_m = TEXELS as f32 / GRIT_TILE_M;
    let mut factor: Vec<f32> =
        (0..TEXELS * TEXELS).map(|i| 0.78 + 0.12 * (hash_unit(&[seed, 0x617, i as u64]) - 0.5)).collect();
    for _ in 0..16_000 {
        let (cx, cy) = (rng.unit() as f32 * TEXELS as f32, rng.unit() as f32 * TEXELS as f32);
        let radius = rng.range(0.004, 0.011) as f32 * per_m;
        let aspect = rng.range(0.6, 1.0) as f32;
        let tone = if rng.chance(0.6) { rng.range(1.05, 1.75) } else { rng.range(0.35, 0.7) } as f32;
        let reach = radius.ceil() as i32 + 1;
        for dy in -reach..=reach {
            for dx in -reach..=reach {
                let (ox, oy) = (cx.floor() + dx as f32 + 0.5 - cx, cy.floor() + dy as f32 + 0.5 - cy);
                if (ox / radius).powi(2) + (oy / (radius * aspect)).powi(2) > 1.0 {
                    continue;
                }
                let x = (cx.floor() as i32 + dx).rem_euclid(TEXELS as i32) as usize;
                let y = (cy.floor() as i32 + dy).rem_euclid(TEXELS as i32) as usize;
                factor[y * TEXELS + x] = tone;
            }
        }
    }
    Texture::new(TEXELS, TEXELS, (GRIT_TILE_M, GRIT_TILE_M), |x, y| factor[y * TEXELS + x])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::photo::PhotoTextures;

    /// Mean and standard deviation of a texture's finest level, read at its texel centres.
    fn statistics(texture: &Texture, texels: (usize, usize), size_m: (f32, f32)) -> (f64, f64) {
        let mut values = Vec::new();
        for y in 0..texels.1 {
            for x in 0..texels.0 {
                let u = (x as f32 + 0.5) * size_m.0 / texels.0 as f32;
                let v = (y as f32 + 0.5) * size_m.1 / texels.1 as f32;
                values.push(f64::from(texture.sample(u, v, 0.0)));
            }
        }
        let mean = values.iter().sum::<f64>() / values.len() as f64;
        (mean, (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / values.len() as f64).sqrt())
    }

    #[test]
    fn photo_textures_keep_the_photographs_statistics() {
        let photo =
            image::GrayImage::from_fn(512, 300, |x, y| image::Luma([((x * 7 + y * 13) % 200 + 20) as u8]));
        let photos = PhotoTextures::from_images(std::path::Path::new("test"), &[photo]).unwrap();
        let options = WorldOptions {
            photo_textures: Some(std::sync::Arc::new(photos.clone())),
            ..WorldOptions::default()
        };
        let palette = Palette::new(3, &options);
        let tile = photos.road(3);
        let (expected_mean, expected_spread) = tile.statistics();
        let (mean, spread) = statistics(&palette.asphalt, tile.size(), (6.0, 3.0));
        assert!(
            (mean - expected_mean).abs() < 0.01 && (spread - expected_spread).abs() < 0.01,
            "{mean} {spread}"
        );
    }
}
