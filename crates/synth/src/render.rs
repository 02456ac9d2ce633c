//! Rendering one view: a z-buffer rasterizer of the world's planar faces (box faces and terrain
//! triangles), exact per-pixel ray-plane shading with mip-mapped textures, and 4× supersampling of
//! the pixels on geometric edges only.
//!
//! Depth is exact: each pixel's depth is the intersection of its centre ray with the plane of the
//! face the rasterizer found there, so stereo pairs and consecutive frames agree to float precision.

use geometry::Se3;

use crate::texture::{band, fast_floor, wrap};
use crate::world::{Block, FAR_FROM_ROAD_M, Material, ROAD_HALF_WIDTH_M, SIDEWALK_EDGE_M, World};

/// Pinhole intrinsics in pixels; pixel centres are at integer coordinates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Intrinsics {
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point x, pixels.
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
}

impl Intrinsics {
    /// KITTI odometry sequences 00–02: 1241×376, fx = fy = 718.856.
    pub const KITTI: Self =
        Self { fx: 718.856, fy: 718.856, cx: 607.1928, cy: 185.2157, width: 1241, height: 376 };
}

/// A rendered view before the sensor model: scene radiance in gray levels and depth.
#[derive(Clone, Debug)]
pub struct View {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Scene brightness per pixel, gray levels (about 0–255), row-major.
    pub radiance: Vec<f32>,
    /// Depth along the optical axis per pixel, metres; 0 where the ray sees sky.
    pub depth_m: Vec<f32>,
}

const NEAR_M: f32 = 0.1;
const FAR_M: f32 = 220.0;
const SKY: u32 = u32::MAX;
/// The grime texture is smooth at 40 cm: its finer levels add nothing.
const GRIME_LEVEL: usize = 2;
/// Pixels between grime samples along a run of one face.
const GRIME_STEP: usize = 8;
const TERRAIN_BIT: u32 = 1 << 31;
/// Direction toward the sun (world, y down): high and to the front left.
const SUN: [f32; 3] = [-0.33, -0.86, 0.39];

type V3 = [f32; 3];

fn dot(a: V3, b: V3) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn cross(a: V3, b: V3) -> V3 {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

/// The camera in `f32`: `R_wc` (columns are camera axes in the world) and the centre.
struct Camera {
    r: [[f32; 3]; 3],
    centre: V3,
    fx: f32,
    fy: f32,
    cx: f32,
    cy: f32,
}

impl Camera {
    fn new(world_from_camera: &Se3, k: &Intrinsics) -> Self {
        let m = world_from_camera.rotation.to_rotation_matrix();
        let m = m.matrix();
        let t = world_from_camera.translation.vector;
        let r = [0, 1, 2].map(|i| [0, 1, 2].map(|j| m[(i, j)] as f32));
        Self {
            r,
            centre: [t.x as f32, t.y as f32, t.z as f32],
            fx: k.fx as f32,
            fy: k.fy as f32,
            cx: k.cx as f32,
            cy: k.cy as f32,
        }
    }

    fn to_camera(&self, p: V3) -> V3 {
        let d = sub(p, self.centre);
        [
            self.r[0][0] * d[0] + self.r[1][0] * d[1] + self.r[2][0] * d[2],
            self.r[0][1] * d[0] + self.r[1][1] * d[1] + self.r[2][1] * d[2],
            self.r[0][2] * d[0] + self.r[1][2] * d[1] + self.r[2][2] * d[2],
        ]
    }

    fn direction_to_world(&self, d: V3) -> V3 {
        [
            self.r[0][0] * d[0] + self.r[0][1] * d[1] + self.r[0][2] * d[2],
            self.r[1][0] * d[0] + self.r[1][1] * d[1] + self.r[1][2] * d[2],
            self.r[2][0] * d[0] + self.r[2][1] * d[1] + self.r[2][2] * d[2],
        ]
    }

    /// The ray through pixel `(x, y)` in camera coordinates, with `z = 1`.
    fn ray(&self, x: f32, y: f32) -> V3 {
        [(x - self.cx) / self.fx, (y - self.cy) / self.fy, 1.0]
    }
}

/// A planar face in world coordinates: its corners (convex, ≤ 4) and outward normal.
struct Face {
    corners: [V3; 4],
    count: usize,
    normal: V3,
}

fn block_face(b: &Block, face: u32) -> Face {
    let e_u = [b.axis.0, 0.0, b.axis.1];
    let e_w = [b.axis.1, 0.0, -b.axis.0];
    let at = |su: f32, sw: f32, y: f32| {
        [
            b.x + su * b.half_u * e_u[0] + sw * b.half_w * e_w[0],
            y,
            b.z + su * b.half_u * e_u[2] + sw * b.half_w * e_w[2],
        ]
    };
    let (t, d) = (b.y_top, b.y_bottom);
    match face {
        0 => Face {
            corners: [at(1.0, -1.0, t), at(1.0, 1.0, t), at(1.0, 1.0, d), at(1.0, -1.0, d)],
            count: 4,
            normal: e_u,
        },
        1 => Face {
            corners: [at(-1.0, 1.0, t), at(-1.0, -1.0, t), at(-1.0, -1.0, d), at(-1.0, 1.0, d)],
            count: 4,
            normal: [-e_u[0], 0.0, -e_u[2]],
        },
        2 => Face {
            corners: [at(1.0, 1.0, t), at(-1.0, 1.0, t), at(-1.0, 1.0, d), at(1.0, 1.0, d)],
            count: 4,
            normal: e_w,
        },
        3 => Face {
            corners: [at(-1.0, -1.0, t), at(1.0, -1.0, t), at(1.0, -1.0, d), at(-1.0, -1.0, d)],
            count: 4,
            normal: [-e_w[0], 0.0, -e_w[2]],
        },
        _ => Face {
            corners: [at(-1.0, -1.0, t), at(1.0, -1.0, t), at(1.0, 1.0, t), at(-1.0, 1.0, t)],
            count: 4,
            normal: [0.0, -1.0, 0.0],
        },
    }
}

fn terrain_triangle(world: &World, id: u32) -> Face {
    let cell = (id & !TERRAIN_BIT) / 2;
    let upper = (id & 1) == 1;
    let (nx, _) = world.terrain.dims();
    let (i, j) = ((cell as usize) % (nx - 1), (cell as usize) / (nx - 1));
    let vertex = |i: usize, j: usize| {
        let (x, z) = world.terrain.position(i, j);
        [x as f32, world.terrain.at(i, j), z as f32]
    };
    let (a, b, c, d) = (vertex(i, j), vertex(i + 1, j), vertex(i + 1, j + 1), vertex(i, j + 1));
    let corners = if upper { [a, c, d, d] } else { [a, b, c, c] };
    let mut normal = cross(sub(corners[1], corners[0]), sub(corners[2], corners[0]));
    let len = dot(normal, normal).sqrt().max(1e-12);
    normal = normal.map(|v| v / len);
    // The terrain faces up (negative y).
    if normal[1] > 0.0 {
        normal = normal.map(|v| -v);
    }
    Face { corners, count: 3, normal }
}

fn face_of(world: &World, id: u32) -> Face {
    if id & TERRAIN_BIT != 0 {
        terrain_triangle(world, id)
    } else {
        block_face(&world.blocks[(id / 5) as usize], id % 5)
    }
}

struct Buffers {
    width: usize,
    height: usize,
    inv_depth: Vec<f32>,
    id: Vec<u32>,
}

impl Buffers {
    /// Rasterizes a face given in world coordinates, keeping the nearest face per pixel centre.
    fn draw(&mut self, camera: &Camera, face: &Face, id: u32) {
        // Back faces are never visible: every solid is closed and the terrain is seen from above.
        if dot(face.normal, sub(camera.centre, face.corners[0])) <= 0.0 {
            return;
        }
        let mut input = [[0.0f32; 3]; 8];
        for (slot, corner) in input.iter_mut().zip(&face.corners[..face.count]) {
            *slot = camera.to_camera(*corner);
        }
        // Clip against the near plane (Sutherland–Hodgman, one plane).
        let mut clipped = [[0.0f32; 3]; 8];
        let mut n = 0;
        for k in 0..face.count {
            let (a, b) = (input[k], input[(k + 1) % face.count]);
            let (ina, inb) = (a[2] >= NEAR_M, b[2] >= NEAR_M);
            if ina {
                clipped[n] = a;
                n += 1;
            }
            if ina != inb {
                let t = (NEAR_M - a[2]) / (b[2] - a[2]);
                clipped[n] = [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]), NEAR_M];
                n += 1;
            }
        }
        if n < 3 {
            return;
        }
        let mut screen = [(0.0f32, 0.0f32); 8];
        let (mut y_min, mut y_max, mut x_min, mut x_max) = (f32::MAX, f32::MIN, f32::MAX, f32::MIN);
        for k in 0..n {
            let p = clipped[k];
            let s = (camera.fx * p[0] / p[2] + camera.cx, camera.fy * p[1] / p[2] + camera.cy);
            screen[k] = s;
            y_min = y_min.min(s.1);
            y_max = y_max.max(s.1);
            x_min = x_min.min(s.0);
            x_max = x_max.max(s.0);
        }
        if x_max < 0.0 || y_max < 0.0 || x_min > (self.width - 1) as f32 || y_min > (self.height - 1) as f32 {
            return;
        }
        // 1/Z is affine in the image for a plane n·p = k (camera frame).
        let normal_c = {
            let n = face.normal;
            [
                camera.r[0][0] * n[0] + camera.r[1][0] * n[1] + camera.r[2][0] * n[2],
                camera.r[0][1] * n[0] + camera.r[1][1] * n[1] + camera.r[2][1] * n[2],
                camera.r[0][2] * n[0] + camera.r[1][2] * n[1] + camera.r[2][2] * n[2],
            ]
        };
        let k = dot(normal_c, camera.to_camera(face.corners[0]));
        if k.abs() < 1e-9 {
            return;
        }
        let a = normal_c[0] / (camera.fx * k);
        let b = normal_c[1] / (camera.fy * k);
        let c = (normal_c[2] - normal_c[0] * camera.cx / camera.fx - normal_c[1] * camera.cy / camera.fy) / k;
        let row0 = y_min.ceil().max(0.0) as usize;
        let row1 = (y_max.floor() as i64).min(self.height as i64 - 1);
        for row in row0..=row1.max(-1) as usize {
            if row as i64 > row1 {
                break;
            }
            let y = row as f32;
            let (mut left, mut right) = (f32::MAX, f32::MIN);
            for e in 0..n {
                let (p, q) = (screen[e], screen[(e + 1) % n]);
                let (lo, hi) = if p.1 < q.1 { (p, q) } else { (q, p) };
                if y < lo.1 || y > hi.1 {
                    continue;
                }
                let x = if hi.1 - lo.1 > 1e-9 {
                    lo.0 + (y - lo.1) * (hi.0 - lo.0) / (hi.1 - lo.1)
                } else {
                    lo.0.min(hi.0)
                };
                let x2 = if hi.1 - lo.1 > 1e-9 { x } else { lo.0.max(hi.0) };
                left = left.min(x);
                right = right.max(x2);
            }
            if left > right {
                continue;
            }
            let x0 = left.ceil().max(0.0) as usize;
            let x1 = (right.floor() as i64).min(self.width as i64 - 1);
            if x1 < x0 as i64 {
                continue;
            }
            let base = row * self.width;
            let mut inv = a * x0 as f32 + b * y + c;
            for x in x0..=x1 as usize {
                if inv > self.inv_depth[base + x] {
                    self.inv_depth[base + x] = inv;
                    self.id[base + x] = id;
                }
                inv += a;
            }
        }
    }
}

/// Gray level seen along world direction `d` (not normalized) when nothing is hit.
fn sky(d: V3) -> f32 {
    let up = -d[1] / dot(d, d).sqrt();
    205.0 + 35.0 * up.clamp(0.0, 1.0)
}

/// What is needed to shade points of one face, computed once per run of pixels.
struct Surface<'a> {
    normal: V3,
    light: f32,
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
    },
}

impl<'a> Surface<'a> {
    fn new(world: &'a World, id: u32, face: &Face) -> Self {
        let light = 0.55 + 0.45 * dot(face.normal, SUN).max(0.0);
        if id & TERRAIN_BIT != 0 {
            return Self { normal: face.normal, light, kind: SurfaceKind::Terrain };
        }
        let block = &world.blocks[(id / 5) as usize];
        let which = id % 5;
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
            light: light * block.tone,
            kind: SurfaceKind::Block { block, which, h_axis, h_offset: h_base + block.offset },
        }
    }

    /// Face coordinates `(h, up)` of world point `p` on a block face, metres.
    fn block_coordinates(block: &Block, h_axis: (f32, f32), h_offset: f32, p: V3) -> (f32, f32, (f32, f32)) {
        let rel = (p[0] - block.x, p[2] - block.z);
        (h_axis.0 * rel.0 + h_axis.1 * rel.1 + h_offset, block.ground_y - p[1], rel)
    }

    /// The weathering factor at `p`: smooth over metres, so callers may interpolate it between
    /// pixels a few apart.
    fn grime(&self, world: &World, p: V3) -> f32 {
        let grime = &world.palette.grime;
        match &self.kind {
            SurfaceKind::Terrain => grime.sample_level(p[0], p[2], GRIME_LEVEL),
            SurfaceKind::Block { block, which, h_axis, h_offset } => {
                let (h, up, rel) = Self::block_coordinates(block, *h_axis, *h_offset, p);
                match (block.material, which) {
                    (Material::Facade(_), 4) => {
                        grime.sample_level(h, rel.0 * block.axis.1 - rel.1 * block.axis.0, GRIME_LEVEL)
                    }
                    (Material::Facade(_), _) => grime.sample_level(h, up, GRIME_LEVEL),
                    _ => 1.0,
                }
            }
        }
    }

    /// Gray level at world point `p` for a pixel footprint of `footprint` metres, with the
    /// weathering factor `grime` from [`Surface::grime`].
    fn shade(&self, world: &World, p: V3, footprint: f32, grime: f32) -> f32 {
        let palette = &world.palette;
        let (block, which, h_axis, h_offset) = match &self.kind {
            SurfaceKind::Terrain => return self.light * terrain_albedo(world, p, footprint, grime),
            SurfaceKind::Block { block, which, h_axis, h_offset } => (*block, *which, *h_axis, *h_offset),
        };
        let (h, up, _) = Self::block_coordinates(block, h_axis, h_offset, p);
        let value = match block.material {
            Material::Facade(style) => {
                if which == 4 {
                    110.0 * grime
                } else {
                    let s = &palette.facades[style as usize];
                    let floor = fast_floor(up / s.floor_m) as f32;
                    let in_floor = up - floor * s.floor_m;
                    let texture = if floor < 1.0 { &s.ground } else { &s.upper };
                    texture.sample(wrap(h, s.bay_m), s.floor_m - in_floor, footprint) * grime
                }
            }
            Material::Car => car_albedo(block, which, h - block.offset, up, footprint),
            Material::Pole => 115.0 + 25.0 * band(up, 2.5, 0.05, footprint),
            Material::Trunk => 0.6 * palette.grass.sample(h, up, footprint),
            Material::Canopy => palette.canopy.sample(h, up, footprint),
        };
        value * self.light
    }
}

/// Unlit gray level of a parked car at face coordinates `(h, up)` metres: tyres, a window band
/// with pillars, a trim line, lights and a plate, so that cars have corners at every scale.
fn car_albedo(block: &Block, which: u32, h: f32, up: f32, footprint: f32) -> f32 {
    let paint = 150.0;
    if which == 4 {
        return paint * 0.9;
    }
    let side = which >= 2;
    let length = 2.0 * if side { block.half_u } else { block.half_w };
    let mut value = paint - 35.0 * band(up, 0.55, 0.02, footprint);
    if side {
        let glass =
            band(up, 1.07, 0.21, footprint) * band(h, 0.5 * length + 0.05, 0.5 * length - 0.6, footprint);
        let pane = (length - 1.1) / 3.0;
        let pillar = (0..4).map(|k| band(h, 0.6 + k as f32 * pane, 0.06, footprint)).fold(0.0f32, f32::max);
        value += (45.0 - value) * glass * (1.0 - pillar);
        for centre in [0.8, length - 0.8] {
            let r = (h - centre).hypot(up - 0.33);
            value += (25.0 - value) * band(r, 0.0, 0.32, footprint);
        }
        value += (28.0 - value) * band(up, 0.08, 0.08, footprint);
    } else {
        let glass = band(up, 1.08, 0.2, footprint) * band(h, 0.5 * length, 0.5 * length - 0.15, footprint);
        value += (50.0 - value) * glass;
        for centre in [0.25, length - 0.25] {
            value += (230.0 - value) * band(h, centre, 0.15, footprint) * band(up, 0.75, 0.07, footprint);
        }
        value += (210.0 - value) * band(h, 0.5 * length, 0.26, footprint) * band(up, 0.5, 0.06, footprint);
        value += (28.0 - value) * band(up, 0.12, 0.12, footprint);
    }
    value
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
        value += walk * palette.sidewalk.sample(p[0], p[2], footprint) * grime;
        weight_left -= walk;
    }
    if weight_left > 0.0 {
        value += weight_left * palette.grass.sample(p[0], p[2], footprint) * grime;
    }
    value
}

/// The pixel footprint in metres on a surface of normal `n`, at depth `z`, along world ray `d`
/// (camera-frame `z = 1`): wider at grazing angles, capped so that grazing ground blurs, never aliases.
fn footprint(n: V3, d: V3, z: f32, inv_fx: f32) -> f32 {
    let cos = (dot(n, d).abs() / dot(d, d).sqrt()).max(0.08);
    z * inv_fx / cos
}

/// The nearest face among `candidates` hit by the camera-frame ray `ray` (z = 1): `(id, depth)`.
fn nearest_hit(camera: &Camera, candidates: &[(u32, Face)], ray: V3) -> Option<(usize, f32)> {
    let d = camera.direction_to_world(ray);
    let mut best: Option<(usize, f32)> = None;
    for (index, (_, face)) in candidates.iter().enumerate() {
        let denom = dot(face.normal, d);
        if denom >= 0.0 {
            continue;
        }
        let t = dot(face.normal, sub(face.corners[0], camera.centre)) / denom;
        if t < NEAR_M || best.is_some_and(|(_, bt)| t >= bt) {
            continue;
        }
        let p = [camera.centre[0] + t * d[0], camera.centre[1] + t * d[1], camera.centre[2] + t * d[2]];
        // Inside the convex face: on the inner side of every edge.
        let inside = (0..face.count).all(|k| {
            let (a, b) = (face.corners[k], face.corners[(k + 1) % face.count]);
            dot(cross(sub(b, a), sub(p, a)), face.normal) >= -1e-5
        });
        if inside {
            best = Some((index, t));
        }
    }
    best
}

/// Renders the world seen from `world_from_camera` with intrinsics `k`.
pub fn render(world: &World, world_from_camera: &Se3, k: &Intrinsics) -> View {
    let camera = Camera::new(world_from_camera, k);
    let (width, height) = (k.width as usize, k.height as usize);
    let mut buffers =
        Buffers { width, height, inv_depth: vec![0.0; width * height], id: vec![SKY; width * height] };
    let half_fov = ((k.width as f32) / camera.fx).max((k.height as f32) / camera.fy) * 0.75 + 0.1;
    let visible = |centre: V3, radius: f32| {
        let c = camera.to_camera(centre);
        c[2] > -radius
            && c[2] - radius < FAR_M
            && c[0].abs() - radius < (c[2] + radius).max(0.0) * half_fov + radius
            && c[1].abs() - radius < (c[2] + radius).max(0.0) * half_fov + radius
    };
    for (index, block) in world.blocks.iter().enumerate() {
        let radius = block.half_u.hypot(block.half_w).hypot(0.5 * (block.y_bottom - block.y_top));
        let centre = [block.x, 0.5 * (block.y_top + block.y_bottom), block.z];
        if !visible(centre, radius) {
            continue;
        }
        for face in 0..5 {
            buffers.draw(&camera, &block_face(block, face), index as u32 * 5 + face);
        }
    }
    let (nx, nz) = world.terrain.dims();
    let cell = world.terrain.cell();
    let (is, js) =
        world.terrain.window(f64::from(camera.centre[0]), f64::from(camera.centre[2]), f64::from(FAR_M));
    for j in js.start..js.end.min(nz - 1) {
        for i in is.start..is.end.min(nx - 1) {
            let (x, z) = world.terrain.position(i, j);
            let centre = [(x + 0.5 * cell) as f32, world.terrain.at(i, j), (z + 0.5 * cell) as f32];
            if !visible(centre, cell as f32) {
                continue;
            }
            let id = TERRAIN_BIT | ((j * (nx - 1) + i) as u32 * 2);
            buffers.draw(&camera, &terrain_triangle(world, id), id);
            buffers.draw(&camera, &terrain_triangle(world, id | 1), id | 1);
        }
    }

    let mut radiance = vec![0.0f32; width * height];
    let mut depth_m = vec![0.0f32; width * height];
    let inv_fx = 1.0 / camera.fx;
    let shade_ray = |surface: &Surface<'_>, ray: V3, z: f32| {
        let d = camera.direction_to_world(ray);
        let p = [camera.centre[0] + z * d[0], camera.centre[1] + z * d[1], camera.centre[2] + z * d[2]];
        surface.shade(world, p, footprint(surface.normal, d, z, inv_fx), surface.grime(world, p))
    };
    let point = |d: V3, z: f32| {
        [camera.centre[0] + z * d[0], camera.centre[1] + z * d[1], camera.centre[2] + z * d[2]]
    };
    for y in 0..height {
        let row = y * width;
        // World ray directions are affine along a row: d(x) = d0 + x · dx.
        let d0 = camera.direction_to_world(camera.ray(0.0, y as f32));
        let dx = camera.direction_to_world([1.0 / camera.fx, 0.0, 0.0]);
        let mut x = 0;
        while x < width {
            let id = buffers.id[row + x];
            let mut end = x + 1;
            while end < width && buffers.id[row + end] == id {
                end += 1;
            }
            if id == SKY {
                for xx in x..end {
                    let f = xx as f32;
                    radiance[row + xx] = sky([d0[0] + f * dx[0], d0[1] + f * dx[1], d0[2] + f * dx[2]]);
                }
            } else {
                let face = face_of(world, id);
                let surface = Surface::new(world, id, &face);
                let ray_at = |xx: usize| {
                    let f = xx as f32;
                    [d0[0] + f * dx[0], d0[1] + f * dx[1], d0[2] + f * dx[2]]
                };
                let point_at = |xx: usize| point(ray_at(xx), 1.0 / buffers.inv_depth[row + xx]);
                // Grime is smooth: sample it every GRIME_STEP pixels and interpolate between.
                let mut chunk = x;
                while chunk < end {
                    let last = (chunk + GRIME_STEP).min(end - 1);
                    let g0 = surface.grime(world, point_at(chunk));
                    let g1 = if last > chunk { surface.grime(world, point_at(last)) } else { g0 };
                    let span = (last - chunk).max(1) as f32;
                    for xx in chunk..(chunk + GRIME_STEP).min(end) {
                        let d = ray_at(xx);
                        let z = 1.0 / buffers.inv_depth[row + xx];
                        depth_m[row + xx] = z;
                        let grime = g0 + (g1 - g0) * ((xx - chunk) as f32 / span);
                        radiance[row + xx] =
                            surface.shade(world, point(d, z), footprint(surface.normal, d, z, inv_fx), grime);
                    }
                    chunk += GRIME_STEP;
                }
            }
            x = end;
        }
    }

    // Supersample where the surface changes (terrain triangles count as one surface).
    let class = |id: u32| if id != SKY && id & TERRAIN_BIT != 0 { TERRAIN_BIT } else { id };
    let mut edge = vec![false; width * height];
    for y in 0..height {
        for x in 0..width {
            let i = y * width + x;
            let c = class(buffers.id[i]);
            if x + 1 < width && class(buffers.id[i + 1]) != c {
                edge[i] = true;
                edge[i + 1] = true;
            }
            if y + 1 < height && class(buffers.id[i + width]) != c {
                edge[i] = true;
                edge[i + width] = true;
            }
        }
    }
    let mut candidates = Vec::with_capacity(9);
    for y in 0..height {
        for x in 0..width {
            let i = y * width + x;
            if !edge[i] {
                continue;
            }
            candidates.clear();
            for yy in y.saturating_sub(1)..(y + 2).min(height) {
                for xx in x.saturating_sub(1)..(x + 2).min(width) {
                    let id = buffers.id[yy * width + xx];
                    if id != SKY && !candidates.iter().any(|(c, _)| *c == id) {
                        candidates.push((id, face_of(world, id)));
                    }
                }
            }
            let mut sum = 0.0;
            for (ox, oy) in [(-0.25, -0.25), (0.25, -0.25), (-0.25, 0.25), (0.25, 0.25)] {
                let ray = camera.ray(x as f32 + ox, y as f32 + oy);
                sum += match nearest_hit(&camera, &candidates, ray) {
                    // `t` is along the world direction of a z = 1 ray: it is the depth.
                    Some((k, t)) => {
                        shade_ray(&Surface::new(world, candidates[k].0, &candidates[k].1), ray, t)
                    }
                    None => sky(camera.direction_to_world(ray)),
                };
            }
            radiance[i] = 0.25 * sum;
        }
    }
    View { width: k.width, height: k.height, radiance, depth_m }
}
