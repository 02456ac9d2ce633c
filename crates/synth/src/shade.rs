//! Shading: what each surface looks like (albedo from textures and analytic patterns) and how it
//! is lit (fixed by face orientation in a clean world; sun, cast shadows and sky light with a
//! sun; the tunnels' dark).

use crate::faces::{Face, V3, dot};
use crate::foliage::LeafFace;
use crate::moment::Moment;
use crate::rng::hash;
use crate::texture::{band, fast_floor, wrap};
use crate::world::{Block, FAR_FROM_ROAD_M, Material, ROAD_HALF_WIDTH_M, SIDEWALK_EDGE_M, World};

/// The grime texture is smooth at 40 cm: its finer levels add nothing.
const GRIME_LEVEL: usize = 2;
/// Direction toward the light of a clean world's fixed shading (world, y down).
const FIXED_LIGHT: V3 = [-0.33, -0.86, 0.39];
/// With a sun: light from the sky (everywhere the sky is open) and from the sun (where it
/// shines), as factors of the albedo. Shadows are about a quarter as bright as sunlit ground.
const SKY_LIGHT: f32 = 0.5;
const SUN_LIGHT: f32 = 1.6;
/// Gray level of a lamp: brighter than any exposure shows.
const LAMP: f32 = 900.0;

/// Gray level seen along world direction `d` (not normalized) when nothing is hit.
pub(crate) fn sky(d: V3) -> f32 {
    let up = -d[1] / dot(d, d).sqrt();
    205.0 + 35.0 * up.clamp(0.0, 1.0)
}

/// How a surface is lit.
#[derive(Clone, Copy)]
enum Lighting {
    /// The clean world's: a factor by face orientation.
    Fixed(f32),
    /// The same in a world with tunnels, whose dark it is multiplied by.
    FixedWithTunnels(f32),
    /// Sky light and, where the shadow map lets it through, sunlight (factors with the tone);
    /// the surface's slope to the rays, for the shadow test.
    Sun { sky: f32, sun: f32, slope: f32 },
}

/// What is needed to shade points of one face, computed once per run of pixels.
pub(crate) struct Surface<'a> {
    pub(crate) normal: V3,
    lighting: Lighting,
    kind: SurfaceKind<'a>,
}

enum SurfaceKind<'a> {
    Terrain,
    Block {
        block: &'a Block,
        which: u32,
        /// `h = dot(h_axis, (p.x - block.x, p.z - block.z)) + h_offset`: the horizontal coordinate
        /// on the face, increasing left to right seen from outside.
        h_axis: (f32, f32),
        h_offset: f32,
        /// The leaves' coordinates on a cutout face.
        leaves: Option<LeafFace>,
        /// A car's look.
        car: Option<CarLook>,
    },
}

impl<'a> Surface<'a> {
    /// The surface of face `face` (id `id`) at the moment `moment`.
    pub(crate) fn new(moment: &'a Moment<'_>, id: u32, face: &Face) -> Self {
        let world = moment.world;
        let lighting = |tone: f32| match world.sun {
            None => {
                let light = (0.55 + 0.45 * dot(face.normal, FIXED_LIGHT).max(0.0)) * tone;
                if world.tunnels.is_empty() {
                    Lighting::Fixed(light)
                } else {
                    Lighting::FixedWithTunnels(light)
                }
            }
            Some(sun) => Lighting::Sun {
                sky: SKY_LIGHT * tone,
                sun: SUN_LIGHT * dot(face.normal, sun).max(0.0) * tone,
                slope: moment.shadow_slope(face.normal),
            },
        };
        let Some((block, which)) = moment.block_of(id) else {
            return Self { normal: face.normal, lighting: lighting(1.0), kind: SurfaceKind::Terrain };
        };
        let (ax, az) = block.axis;
        // along_u = (ax, az)·rel, along_w = (az, -ax)·rel.
        let (h_axis, h_base) = match which {
            0 => ((az, -ax), block.half_w),
            1 => ((-az, ax), block.half_w),
            2 => ((-ax, -az), block.half_u),
            3 => ((ax, az), block.half_u),
            _ => ((ax, az), 0.0),
        };
        Self {
            normal: face.normal,
            lighting: lighting(block.tone),
            kind: SurfaceKind::Block {
                block,
                which,
                h_axis,
                h_offset: h_base + block.offset,
                leaves: block.material.is_cutout().then(|| LeafFace::new(block, which)),
                car: (block.material == Material::Car)
                    .then(|| CarLook::new(block, world.unique, world.rough)),
            },
        }
    }

    /// The leaves' coordinates of a cutout face, `None` for a solid one.
    pub(crate) fn leaf_face(&self) -> Option<&LeafFace> {
        match &self.kind {
            SurfaceKind::Block { leaves, .. } => leaves.as_ref(),
            SurfaceKind::Terrain => None,
        }
    }

    /// The light falling on `p` of this surface, as a factor of its albedo.
    #[inline(always)]
    fn light(&self, moment: &Moment<'_>, p: V3) -> f32 {
        match self.lighting {
            Lighting::Fixed(light) => light,
            Lighting::FixedWithTunnels(light) => light * moment.world.daylight(p),
            Lighting::Sun { sky, sun, slope } => {
                let daylight = if moment.world.tunnels.is_empty() { 1.0 } else { moment.world.daylight(p) };
                let direct = if sun > 0.0 { moment.sunlight(p, slope) } else { 0.0 };
                sky * daylight + sun * direct
            }
        }
    }

    /// Face coordinates `(h, up)` of world point `p` on a block face, metres.
    fn block_coordinates(block: &Block, h_axis: (f32, f32), h_offset: f32, p: V3) -> (f32, f32, (f32, f32)) {
        let rel = (p[0] - block.x, p[2] - block.z);
        (h_axis.0 * rel.0 + h_axis.1 * rel.1 + h_offset, block.ground_y - p[1], rel)
    }

    /// The weathering factor at `p`: smooth over metres, so callers may interpolate it between
    /// pixels a few apart.
    pub(crate) fn grime(&self, world: &World, p: V3) -> f32 {
        let grime = &world.palette.grime;
        match &self.kind {
            SurfaceKind::Terrain => grime.sample_level(p[0], p[2], GRIME_LEVEL),
            SurfaceKind::Block { block, which, h_axis, h_offset, .. } => {
                let (h, up, rel) = Self::block_coordinates(block, *h_axis, *h_offset, p);
                match (block.material, which) {
                    (Material::Facade(_), 4) => {
                        grime.sample_level(h, rel.0 * block.axis.1 - rel.1 * block.axis.0, GRIME_LEVEL)
                    }
                    (Material::Facade(_) | Material::Concrete, _) => grime.sample_level(h, up, GRIME_LEVEL),
                    _ => 1.0,
                }
            }
        }
    }

    /// Gray level at world point `p` for a pixel footprint of `footprint` metres, with the
    /// weathering factor `grime` from [`Surface::grime`].
    pub(crate) fn shade(&self, moment: &Moment<'_>, p: V3, footprint: f32, grime: f32) -> f32 {
        let world = moment.world;
        let palette = &world.palette;
        let (block, which, h_axis, h_offset, leaf_face, car) = match &self.kind {
            SurfaceKind::Terrain => {
                return self.light(moment, p) * terrain_albedo(world, p, footprint, grime);
            }
            SurfaceKind::Block { block, which, h_axis, h_offset, leaves, car } => {
                (*block, *which, *h_axis, *h_offset, leaves.as_ref(), car.as_ref())
            }
        };
        let (h, up, _) = Self::block_coordinates(block, h_axis, h_offset, p);
        let value = match block.material {
            Material::Facade(style) => {
                if which >= 4 {
                    110.0 * grime
                } else {
                    let s = &palette.facades[style as usize];
                    let floor = fast_floor(up / s.floor_m) as f32;
                    let in_floor = up - floor * s.floor_m;
                    let texture = if floor < 1.0 { &s.ground } else { &s.upper };
                    let value = texture.sample(wrap(h, s.bay_m), s.floor_m - in_floor, footprint) * grime;
                    if world.unique && floor >= 1.0 {
                        own_window(block, s.window, s.bay_m, h, floor, in_floor, footprint, value)
                    } else {
                        value
                    }
                }
            }
            Material::Car => {
                let look = car.copied().unwrap_or_else(|| CarLook::new(block, world.unique, world.rough));
                car_albedo(block, &look, which, h - block.offset, up, footprint)
            }
            Material::Pole => 115.0 + 25.0 * band(up, 2.5, 0.05, footprint),
            Material::Trunk => 0.6 * palette.grass.sample(h, up, footprint),
            Material::Canopy => palette.canopy.sample(h, up, footprint),
            Material::Crown | Material::Hedge => match (&palette.leaves, leaf_face) {
                (Some(leaves), Some(face)) => {
                    let (uv, _) = face.at(p);
                    leaves.albedo.sample(uv[0], uv[1], footprint)
                }
                _ => palette.canopy.sample(h, up, footprint),
            },
            Material::Concrete => {
                let seams =
                    band(wrap(h, 5.0), 2.5, 0.02, footprint).max(band(wrap(up, 1.5), 0.75, 0.015, footprint));
                (135.0 - 50.0 * seams) * grime
            }
            Material::Lamp => return LAMP,
            Material::Cyclist => cyclist_albedo(block, which, h - block.offset, up, footprint),
            Material::Pedestrian => pedestrian_albedo(block, which, h - block.offset, up, footprint),
        };
        value * self.light(moment, p)
    }
}

/// A facade's window varied on its own (no exact repeats): the glass brighter or darker (what is
/// behind it, reflections), and in some windows a blind drawn down part of the way.
#[allow(clippy::too_many_arguments)]
#[inline(never)] // rare next to walls and ground: kept out of `shade`'s frame
fn own_window(
    block: &Block,
    window: [f32; 4],
    bay_m: f32,
    h: f32,
    floor: f32,
    in_floor: f32,
    footprint: f32,
    value: f32,
) -> f32 {
    let [x0, x1, y0, y1] = window;
    let x = wrap(h, bay_m);
    let inside = band(x, 0.5 * (x0 + x1), 0.5 * (x1 - x0), footprint)
        * band(in_floor, 0.5 * (y0 + y1), 0.5 * (y1 - y0), footprint);
    if inside <= 0.0 {
        return value;
    }
    let key = hash(&[u64::from(block.variant), fast_floor(h / bay_m) as u64, floor as u64]);
    let unit = |shift: u32| ((key >> shift) & 0xffff) as f32 / 65536.0;
    let mut glass = value * (0.5 + 1.1 * unit(0));
    if unit(16) < 0.4 {
        let drawn = (y1 - y0) * (0.15 + 0.8 * unit(32));
        let blind = band(in_floor, y1 - 0.5 * drawn, 0.5 * drawn, footprint);
        let slats = 1.0 - 0.25 * band(wrap(in_floor, 0.05), 0.025, 0.006, footprint);
        let tone = 120.0 + 100.0 * unit(48);
        glass += (tone * slats - glass) * blind;
    }
    value + (glass - value) * inside
}

/// What makes one car look as it does, worked out once per face.
#[derive(Clone, Copy)]
pub(crate) struct CarLook {
    /// The window line (centre, half height) on the sides, and at the ends, metres.
    window_line: (f32, f32),
    front_line: (f32, f32),
    panes: f32,
    /// Tyre radius, metres.
    wheel: f32,
    hub: bool,
    stripe: bool,
    /// With rough surfaces: the gray level of the sky its glass and paint mirror.
    mirrored_sky: Option<f32>,
}

impl CarLook {
    /// The clean tier's car, or with `unique` each car its own window line, pillars, wheels and
    /// stripe; with `rough`, glass and paint mirror the street.
    fn new(block: &Block, unique: bool, rough: bool) -> Self {
        let mirrored_sky = rough.then(|| 0.75 * tone_of(block, 0x5C0, 150.0, 235.0));
        if !unique {
            return Self {
                window_line: (1.07, 0.21),
                front_line: (1.08, 0.2),
                panes: 3.0,
                wheel: 0.32,
                hub: false,
                stripe: false,
                mirrored_sky,
            };
        }
        let key = hash(&[u64::from(block.variant), 0xCA7]);
        let unit = |shift: u32| ((key >> shift) & 0xffff) as f32 / 65536.0;
        let window_line = (1.0 + 0.16 * unit(0), 0.17 + 0.08 * unit(16));
        Self {
            window_line,
            front_line: (window_line.0 + 0.01, window_line.1 - 0.01),
            panes: 2.0 + (unit(32) * 2.99).floor(),
            wheel: 0.27 + 0.08 * unit(48),
            hub: true,
            stripe: unit(8) < 0.3,
            mirrored_sky,
        }
    }
}

/// Unlit gray level of a car at face coordinates `(h, up)` metres: tyres, a window band with
/// pillars, a trim line, lights and a plate, so that cars have corners at every scale.
#[inline(never)] // rare next to walls and ground: kept out of `shade`'s frame
fn car_albedo(block: &Block, look: &CarLook, which: u32, h: f32, up: f32, footprint: f32) -> f32 {
    let paint = 150.0;
    if which >= 4 {
        return paint * 0.9;
    }
    let side = which >= 2;
    let length = 2.0 * if side { block.half_u } else { block.half_w };
    let mut value = paint - 35.0 * band(up, 0.55, 0.02, footprint);
    if let Some(sky) = look.mirrored_sky {
        // Glossy paint mirrors the street: the bright sky above a stepped skyline, the dark road
        // below it, on the body under the windows.
        let mirrored = reflection(block, sky, h + 0.17, up - 0.62, 0.2, footprint) / 200.0;
        value *= 0.6 + 0.6 * mirrored;
    }
    if look.stripe {
        value += (235.0 - value) * band(up, 0.8, 0.04, footprint);
    }
    if side {
        let (centre, half) = look.window_line;
        let glass =
            band(up, centre, half, footprint) * band(h, 0.5 * length + 0.05, 0.5 * length - 0.6, footprint);
        let pane = (length - 1.1) / look.panes;
        let pillar = (0..=look.panes as usize)
            .map(|k| band(h, 0.6 + k as f32 * pane, 0.06, footprint))
            .fold(0.0f32, f32::max);
        let pane_tone =
            look.mirrored_sky.map_or(45.0, |sky| reflection(block, sky, h, up - centre, half, footprint));
        value += (pane_tone - value) * glass * (1.0 - pillar);
        for centre in [0.8, length - 0.8] {
            let r = (h - centre).hypot(up - 0.33);
            value += (25.0 - value) * band(r, 0.0, look.wheel, footprint);
            if look.hub {
                value += (160.0 - value) * band(r, 0.0, 0.4 * look.wheel, footprint);
            }
        }
        value += (28.0 - value) * band(up, 0.08, 0.08, footprint);
    } else {
        let (centre, half) = look.front_line;
        let glass = band(up, centre, half, footprint) * band(h, 0.5 * length, 0.5 * length - 0.15, footprint);
        let pane_tone =
            look.mirrored_sky.map_or(50.0, |sky| reflection(block, sky, h, up - centre, half, footprint));
        value += (pane_tone - value) * glass;
        for centre in [0.25, length - 0.25] {
            value += (230.0 - value) * band(h, centre, 0.15, footprint) * band(up, 0.75, 0.07, footprint);
        }
        value += (210.0 - value) * band(h, 0.5 * length, 0.26, footprint) * band(up, 0.5, 0.06, footprint);
        value += (28.0 - value) * band(up, 0.12, 0.12, footprint);
    }
    value
}

/// The street mirrored in a car's glass or paint at `h` along it and `v` above the middle of a
/// band of half height `half`: the sky (gray level `sky`) above a skyline that steps along the
/// car, dark below.
fn reflection(block: &Block, sky: f32, h: f32, v: f32, half: f32, footprint: f32) -> f32 {
    let step = fast_floor(h / 0.35);
    let skyline = half * (0.5 * tone_of(block, 0x5C1_u64.wrapping_add(step as u64), -1.0, 1.0) - 0.1);
    35.0 + (sky - 35.0) * band(v, half + skyline, half - skyline, footprint)
}

/// A tone from an instance's variant, in `[lo, hi)`.
fn tone_of(block: &Block, salt: u64, lo: f32, hi: f32) -> f32 {
    lo + (hi - lo) * ((hash(&[u64::from(block.variant), salt]) >> 40) as f32 / (1u64 << 24) as f32)
}

/// Unlit gray level of a pedestrian: legs, a torso with arms at its sides, a head.
#[inline(never)] // rare next to walls and ground: kept out of `shade`'s frame
fn pedestrian_albedo(block: &Block, which: u32, h: f32, up: f32, footprint: f32) -> f32 {
    let height = block.ground_y - block.y_top;
    if which >= 4 {
        return 60.0; // hair
    }
    let width = 2.0 * if which >= 2 { block.half_u } else { block.half_w };
    let centre = 0.5 * width;
    let trousers = tone_of(block, 1, 20.0, 120.0);
    let shirt = tone_of(block, 2, 40.0, 230.0);
    let legs = band(up, 0.24 * height, 0.24 * height, footprint);
    let torso = band(up, 0.66 * height, 0.18 * height, footprint);
    let head = band(up, 0.93 * height, 0.07 * height, footprint) * band(h, centre, 0.1, footprint);
    let gap = band(h, centre, 0.03, footprint) * legs;
    let arms = band((h - centre).abs(), 0.42 * width, 0.07 * width, footprint) * torso;
    let mut value = 90.0;
    value += (trousers - value) * legs * (1.0 - gap);
    value += (shirt - value) * torso;
    value += (0.8 * shirt - value) * arms;
    value += (150.0 - value) * head;
    value
}

/// Unlit gray level of a cyclist seen from the side or the ends: two wheels, the frame, the rider.
#[inline(never)] // rare next to walls and ground: kept out of `shade`'s frame
fn cyclist_albedo(block: &Block, which: u32, h: f32, up: f32, footprint: f32) -> f32 {
    if which >= 4 {
        return 70.0;
    }
    let length = 2.0 * if which >= 2 { block.half_u } else { block.half_w };
    let jacket = tone_of(block, 3, 40.0, 230.0);
    let mut value: f32 = 0.0;
    let mut cover: f32 = 0.0;
    if which >= 2 {
        for centre in [0.34, length - 0.34] {
            let r = (h - centre).hypot(up - 0.34);
            let tyre = band(r, 0.32, 0.03, footprint);
            let spokes = band(r, 0.0, 0.3, footprint) * 0.15;
            value += 25.0 * tyre + 160.0 * spokes * (1.0 - tyre);
            cover = cover.max(tyre).max(spokes);
        }
        let frame = band(up, 0.62, 0.03, footprint) * band(h, 0.5 * length, 0.35, footprint);
        value += (200.0 - value) * frame;
        cover = cover.max(frame);
    }
    let rider = band(up, 1.18, 0.35, footprint) * band(h, 0.5 * length, 0.22, footprint);
    let head = band(up, 1.62, 0.11, footprint) * band(h, 0.5 * length + 0.1, 0.1, footprint);
    value += (jacket - value) * rider;
    value += (150.0 - value) * head;
    cover = cover.max(rider).max(head);
    // Between the parts the box shows the street behind it only in spirit: a dark, even fill.
    value + (1.0 - cover) * 55.0
}

/// Unlit gray level of the ground at `p`: road with markings, curb, sidewalk, verge.
fn terrain_albedo(world: &World, p: V3, footprint: f32, grime: f32) -> f32 {
    let palette = &world.palette;
    let (dist, arc) = world.road_distance.sample_pair(
        &world.road_arc,
        f64::from(p[0]),
        f64::from(p[2]),
        (FAR_FROM_ROAD_M, 0.0),
    );
    let mut value = 0.0;
    let mut weight_left = 1.0;
    let road = band(dist, 0.0, ROAD_HALF_WIDTH_M, footprint);
    if road > 0.0 {
        let mut asphalt = palette.asphalt.sample(p[0], p[2], footprint) * grime;
        if let Some(grit) = &palette.grit {
            asphalt *= grit.sample(p[0], p[2], footprint);
        }
        let dash = band(wrap(arc + 0.3, 9.0), 1.5, 1.5, footprint);
        let paint = (band(dist, 1.75, 0.06, footprint) * dash).max(band(dist, 5.6, 0.08, footprint));
        asphalt += (205.0 - asphalt) * paint;
        value += road * asphalt;
        weight_left -= road;
    }
    if weight_left <= 0.0 {
        return value;
    }
    let curb = band(dist, ROAD_HALF_WIDTH_M + 0.075, 0.075, footprint).min(weight_left);
    if curb > 0.0 {
        value += curb * 180.0 * grime;
        weight_left -= curb;
    }
    let walk_half = 0.5 * (SIDEWALK_EDGE_M - ROAD_HALF_WIDTH_M - 0.15);
    let walk = band(dist, ROAD_HALF_WIDTH_M + 0.15 + walk_half, walk_half, footprint).min(weight_left);
    if walk > 0.0 {
        let mut paver = palette.sidewalk.sample(p[0], p[2], footprint) * grime;
        if let Some(grit) = &palette.grit {
            paver *= grit.sample(0.6 * p[2], 0.6 * p[0], footprint);
        }
        value += walk * paver;
        weight_left -= walk;
    }
    if weight_left > 0.0 {
        value += weight_left * palette.grass.sample(p[0], p[2], footprint) * grime;
    }
    value
}
