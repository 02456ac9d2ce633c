//! Rendering one view: a z-buffer rasterizer of the world's planar faces (box faces and terrain
//! triangles; leaves alpha-tested), exact per-pixel ray-plane shading with mip-mapped textures,
//! 4× supersampling of the pixels on geometric edges only (2× where leaves are among the faces),
//! and, when asked, the image motion of every pixel for the sensor's exposure.
//!
//! Depth is exact: each pixel's depth is the intersection of its centre ray with the plane of the
//! face the rasterizer found there, so stereo pairs and consecutive frames agree to float precision.

use geometry::Se3;

use crate::faces::{FACES_PER_BOX, Face, SKY, TERRAIN_BIT, V3, box_face, cross, dot, sub, terrain_triangle};
use crate::foliage::{LeafFace, Leaves};
use crate::moment::Moment;
use crate::shade::{Surface, sky};
use crate::shadow::Detail;
use crate::world::World;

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

/// A rendered view before the sensor model: scene radiance in gray levels, depth, what moves.
#[derive(Clone, Debug)]
pub struct View {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Scene brightness per pixel, gray levels at unit gain (about 0–255), row-major.
    pub radiance: Vec<f32>,
    /// Depth along the optical axis per pixel, metres; 0 where the ray sees sky.
    pub depth_m: Vec<f32>,
    /// Whether the pixel's centre sees a moving object (a car, cyclist or pedestrian), row-major.
    pub moving: Vec<bool>,
    /// Image motion of the point each pixel sees, pixels per second `(x, y)`, when asked for.
    pub motion: Option<Vec<[f32; 2]>>,
}

/// A camera's motion at an instant, world frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraMotion {
    /// Velocity of the camera centre, metres per second.
    pub linear: [f64; 3],
    /// Angular velocity, radians per second.
    pub angular: [f64; 3],
}

const NEAR_M: f32 = 0.1;
const FAR_M: f32 = 220.0;
/// Pixels between grime samples along a run of one face.
const GRIME_STEP: usize = 8;
/// Sub-pixel samples of an edge pixel where leaves are among the faces (the diagonal).
const SAMPLES: [(f32, f32); 2] = [(-0.25, -0.25), (0.25, 0.25)];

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
        self.rotate_to_camera(sub(p, self.centre))
    }

    fn rotate_to_camera(&self, d: V3) -> V3 {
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

/// A hasher for face ids: they are spread well enough to be their own hash once mixed.
#[derive(Default)]
struct IdHasher(u64);

impl std::hash::Hasher for IdHasher {
    fn finish(&self) -> u64 {
        self.0
    }
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 = (self.0 << 8 | u64::from(b)).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        }
    }
    fn write_u32(&mut self, id: u32) {
        self.0 = u64::from(id).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    }
}

struct Buffers {
    width: usize,
    height: usize,
    inv_depth: Vec<f32>,
    id: Vec<u32>,
}

impl Buffers {
    /// Rasterizes a face given in world coordinates, keeping the nearest face per pixel centre;
    /// a cutout face only where its leaves are.
    fn draw(&mut self, camera: &Camera, face: &Face, id: u32, cutout: Option<(&Leaves, LeafFace)>) {
        // Back faces of solids are never visible: every solid is closed and the terrain is seen
        // from above. Leaves show their back faces through their holes.
        if cutout.is_none() && dot(face.normal, sub(camera.centre, face.corners[0])) <= 0.0 {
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
        let normal_c = camera.rotate_to_camera(face.normal);
        let k = dot(normal_c, camera.to_camera(face.corners[0]));
        if k.abs() < 1e-9 {
            return;
        }
        let a = normal_c[0] / (camera.fx * k);
        let b = normal_c[1] / (camera.fy * k);
        let c = (normal_c[2] - normal_c[0] * camera.cx / camera.fx - normal_c[1] * camera.cy / camera.fy) / k;
        let dx = camera.direction_to_world([1.0 / camera.fx, 0.0, 0.0]);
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
            let inv0 = a * x0 as f32 + b * y + c;
            let (depths, ids) =
                (&mut self.inv_depth[base..base + self.width], &mut self.id[base..base + self.width]);
            match &cutout {
                None => {
                    let mut inv = inv0;
                    for x in x0..=x1 as usize {
                        if inv > depths[x] {
                            depths[x] = inv;
                            ids[x] = id;
                        }
                        inv += a;
                    }
                }
                Some((leaves, leaf_face)) => {
                    let d0 = camera.direction_to_world(camera.ray(0.0, y));
                    let mut inv = inv0;
                    for x in x0..=x1 as usize {
                        if inv > depths[x] {
                            let z = 1.0 / inv;
                            let f = x as f32;
                            let p = [
                                camera.centre[0] + z * (d0[0] + f * dx[0]),
                                camera.centre[1] + z * (d0[1] + f * dx[1]),
                                camera.centre[2] + z * (d0[2] + f * dx[2]),
                            ];
                            if leaves.covers(leaf_face, p, 1.5 * z / camera.fx) {
                                depths[x] = inv;
                                ids[x] = id;
                            }
                        }
                        inv += a;
                    }
                }
            }
        }
    }
}

/// The pixel footprint in metres on a surface of normal `n`, at depth `z`, along world ray `d`
/// (camera-frame `z = 1`), for choosing a texture's level: on a surface seen at a grazing angle the
/// footprint is `z / f` across the ray and `z / (f cos)` along it. `sharp` takes their geometric
/// mean (as a camera resolves the road across the view: a little aliasing along the ray, the
/// detail across it), else the long side (grazing ground blurs, never aliases).
fn footprint(n: V3, d: V3, z: f32, inv_fx: f32, sharp: bool) -> f32 {
    let cos = (dot(n, d).abs() / dot(d, d).sqrt()).max(0.08);
    if sharp { z * inv_fx / cos.sqrt() } else { z * inv_fx / cos }
}

/// The nearest face among `candidates` hit by the camera-frame ray `ray` (z = 1): `(index, depth)`.
fn nearest_hit<'a, 'm: 'a>(
    moment: &Moment<'_>,
    camera: &Camera,
    candidates: impl Iterator<Item = &'a (Face, Surface<'m>)>,
    ray: V3,
) -> Option<(usize, f32)> {
    let d = camera.direction_to_world(ray);
    let mut best: Option<(usize, f32)> = None;
    for (index, (face, surface)) in candidates.enumerate() {
        let denom = dot(face.normal, d);
        // Candidates face the camera (leaves are turned toward it).
        if denom >= 0.0 {
            continue;
        }
        let t = dot(face.normal, sub(face.corners[0], camera.centre)) / denom;
        if t < NEAR_M || best.is_some_and(|(_, bt)| t >= bt) {
            continue;
        }
        let p = [camera.centre[0] + t * d[0], camera.centre[1] + t * d[1], camera.centre[2] + t * d[2]];
        let leaf_face = surface.leaf_face();
        // Inside the convex face: on the inner side of every edge (leaves turned toward the
        // camera may wind either way).
        let side = |k: usize| {
            let (a, b) = (face.corners[k], face.corners[(k + 1) % face.count]);
            dot(cross(sub(b, a), sub(p, a)), face.normal)
        };
        let inside = (0..face.count).all(|k| side(k) >= -1e-5)
            || (leaf_face.is_some() && (0..face.count).all(|k| side(k) <= 1e-5));
        let covered = || {
            leaf_face.is_none_or(|f| {
                moment.world.palette.leaves.as_ref().is_none_or(|leaves| leaves.covers(f, p, t / camera.fx))
            })
        };
        if inside && covered() {
            best = Some((index, t));
        }
    }
    best
}

/// Renders the world as it is at `time_s`, seen from `world_from_camera` with intrinsics `k`.
pub fn render(world: &World, world_from_camera: &Se3, k: &Intrinsics, time_s: f64) -> View {
    let moment = Moment::new(world, time_s, world_from_camera, false, Detail::IMAGE);
    render_at(&moment, world_from_camera, k, None)
}

/// Renders `moment` seen from `world_from_camera`; with `motion`, also each pixel's image motion.
pub(crate) fn render_at(
    moment: &Moment<'_>,
    world_from_camera: &Se3,
    k: &Intrinsics,
    motion: Option<&CameraMotion>,
) -> View {
    let camera = Camera::new(world_from_camera, k);
    let (width, height) = (k.width as usize, k.height as usize);
    let buffers = rasterize(moment, &camera, width, height);
    let edge = surface_edges(&buffers);
    let (mut radiance, depth_m) = shade_pixels(moment, &camera, &buffers, &edge);
    supersample_edges(moment, &camera, &buffers, &edge, &mut radiance);
    let moving: Vec<bool> = if moment.has_traffic() {
        buffers.id.iter().map(|&id| moment.is_moving(id)).collect()
    } else {
        vec![false; width * height]
    };
    let motion = motion.map(|m| image_motion(moment, &camera, m, &buffers.id, &depth_m, width, height));
    View { width: k.width, height: k.height, radiance, depth_m, moving, motion }
}

/// The nearest face at each pixel of a `width × height` image, and its inverse depth: every box
/// and terrain triangle within the camera's reach drawn into the depth buffer.
fn rasterize(moment: &Moment<'_>, camera: &Camera, width: usize, height: usize) -> Buffers {
    let world = moment.world;
    let mut buffers =
        Buffers { width, height, inv_depth: vec![0.0; width * height], id: vec![SKY; width * height] };
    let half_fov = ((width as f32) / camera.fx).max((height as f32) / camera.fy) * 0.75 + 0.1;
    let visible = |centre: V3, radius: f32| {
        let c = camera.to_camera(centre);
        c[2] > -radius
            && c[2] - radius < FAR_M
            && c[0].abs() - radius < (c[2] + radius).max(0.0) * half_fov + radius
            && c[1].abs() - radius < (c[2] + radius).max(0.0) * half_fov + radius
    };
    for (index, block) in moment.all_blocks().enumerate() {
        let radius = block.half_u.hypot(block.half_w).hypot(0.5 * (block.y_bottom - block.y_top));
        let centre = [block.x, 0.5 * (block.y_top + block.y_bottom), block.z];
        if !visible(centre, radius) {
            continue;
        }
        let leaves = world.palette.leaves.as_ref().filter(|_| block.material.is_cutout());
        // Crowns show the back faces of their sides and top through their holes; no face of
        // theirs points down (seen from below, a flat underside looks like a plate, not leaves).
        let faces = if block.material.is_seen_from_below() { 6 } else { 5 };
        for face in 0..faces {
            let (corners, normal) = box_face(block, face);
            let id = index as u32 * FACES_PER_BOX + face;
            let cutout = leaves.map(|l| (l, LeafFace::new(block, face)));
            buffers.draw(camera, &Face { corners, count: 4, normal }, id, cutout);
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
            buffers.draw(camera, &terrain_triangle(world, id), id, None);
            buffers.draw(camera, &terrain_triangle(world, id | 1), id | 1, None);
        }
    }
    buffers
}

/// Pixels where the surface changes (terrain triangles count as one surface): they are
/// supersampled.
fn surface_edges(buffers: &Buffers) -> Vec<bool> {
    let (width, height) = (buffers.width, buffers.height);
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
    edge
}

/// Radiance and depth (metres) of every pixel, shaded at its centre; edge pixels get their
/// depth only, their radiance comes from [`supersample_edges`].
fn shade_pixels(
    moment: &Moment<'_>,
    camera: &Camera,
    buffers: &Buffers,
    edge: &[bool],
) -> (Vec<f32>, Vec<f32>) {
    let world = moment.world;
    let (width, height) = (buffers.width, buffers.height);
    let mut radiance = vec![0.0f32; width * height];
    let mut depth_m = vec![0.0f32; width * height];
    let inv_fx = 1.0 / camera.fx;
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
                let face = moment.face_seen_from(id, camera.centre);
                let surface = Surface::new(moment, id, &face);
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
                        if edge[row + xx] {
                            continue;
                        }
                        let grime = g0 + (g1 - g0) * ((xx - chunk) as f32 / span);
                        radiance[row + xx] = surface.shade(
                            moment,
                            point(d, z),
                            footprint(surface.normal, d, z, inv_fx, world.rough),
                            grime,
                        );
                    }
                    chunk += GRIME_STEP;
                }
            }
            x = end;
        }
    }

    (radiance, depth_m)
}

/// Shades each edge pixel from sub-pixel samples, each hitting the nearest of the faces around
/// the pixel.
fn supersample_edges(
    moment: &Moment<'_>,
    camera: &Camera,
    buffers: &Buffers,
    edge: &[bool],
    radiance: &mut [f32],
) {
    let world = moment.world;
    let (width, height) = (buffers.width, buffers.height);
    let inv_fx = 1.0 / camera.fx;
    let shade_ray = |surface: &Surface<'_>, ray: V3, z: f32| {
        let d = camera.direction_to_world(ray);
        let p = [camera.centre[0] + z * d[0], camera.centre[1] + z * d[1], camera.centre[2] + z * d[2]];
        surface.shade(
            moment,
            p,
            footprint(surface.normal, d, z, inv_fx, world.rough),
            surface.grime(world, p),
        )
    };
    // Supersampled below, with every sample shaded.
    // The faces around each edge pixel, made once per row band (neighbouring edge pixels share
    // most of them).
    let mut made: Vec<(Face, Surface<'_>)> = Vec::new();
    let mut index_of: std::collections::HashMap<u32, usize, std::hash::BuildHasherDefault<IdHasher>> =
        Default::default();
    let mut candidates: Vec<usize> = Vec::with_capacity(9);
    for y in 0..height {
        made.clear();
        index_of.clear();
        for x in 0..width {
            let i = y * width + x;
            if !edge[i] {
                continue;
            }
            candidates.clear();
            for yy in y.saturating_sub(1)..(y + 2).min(height) {
                for xx in x.saturating_sub(1)..(x + 2).min(width) {
                    let id = buffers.id[yy * width + xx];
                    if id == SKY {
                        continue;
                    }
                    let k = *index_of.entry(id).or_insert_with(|| {
                        let face = moment.face_seen_from(id, camera.centre);
                        let surface = Surface::new(moment, id, &face);
                        made.push((face, surface));
                        made.len() - 1
                    });
                    if !candidates.contains(&k) {
                        candidates.push(k);
                    }
                }
            }
            // Four samples; two (the diagonal) where leaves are among the faces: their outlines
            // are everywhere in a crown, and ragged anyway.
            let leafy = candidates.iter().any(|&k| made[k].1.leaf_face().is_some());
            let offsets: &[(f32, f32)] = if leafy {
                &SAMPLES[..2]
            } else {
                &[(-0.25, -0.25), (0.25, -0.25), (-0.25, 0.25), (0.25, 0.25)]
            };
            let mut sum = 0.0;
            for &(ox, oy) in offsets {
                let ray = camera.ray(x as f32 + ox, y as f32 + oy);
                sum += match nearest_hit(moment, camera, candidates.iter().map(|&k| &made[k]), ray) {
                    // `t` is along the world direction of a z = 1 ray: it is the depth.
                    Some((k, t)) => shade_ray(&made[candidates[k]].1, ray, t),
                    None => sky(camera.direction_to_world(ray)),
                };
            }
            radiance[i] = if offsets.len() == 4 { 0.25 * sum } else { 0.5 * sum };
        }
    }
}

/// Image motion of the point each pixel sees, pixels per second, for a camera moving with
/// `motion`: `d/dt` of its projection, the point moving with its box (or standing still, or at
/// infinity for the sky). In camera coordinates a point moves by `Rᵀ v_p − v − ω × P`, with the
/// camera's velocity `v` and angular velocity `ω` turned into its own frame.
fn image_motion(
    moment: &Moment<'_>,
    camera: &Camera,
    motion: &CameraMotion,
    ids: &[u32],
    depth_m: &[f32],
    width: usize,
    height: usize,
) -> Vec<[f32; 2]> {
    let v = camera.rotate_to_camera(motion.linear.map(|v| v as f32));
    let w = camera.rotate_to_camera(motion.angular.map(|v| v as f32));
    let mut out = vec![[0.0f32; 2]; width * height];
    for y in 0..height {
        let ry = (y as f32 - camera.cy) / camera.fy;
        for x in 0..width {
            let i = y * width + x;
            let rx = (x as f32 - camera.cx) / camera.fx;
            let id = ids[i];
            let z = if id == SKY { 1.0 } else { depth_m[i] };
            let p = [rx * z, ry * z, z];
            let mut dp = cross(p, w);
            if id != SKY {
                dp = sub(dp, v);
                if moment.is_moving(id) {
                    let d = camera.direction_to_world([rx, ry, 1.0]);
                    let world_point = [
                        camera.centre[0] + z * d[0],
                        camera.centre[1] + z * d[1],
                        camera.centre[2] + z * d[2],
                    ];
                    let v_p = camera.rotate_to_camera(moment.velocity(id, world_point));
                    dp = [dp[0] + v_p[0], dp[1] + v_p[1], dp[2] + v_p[2]];
                }
            }
            // u = fx X / Z + cx: du/dt = fx (dX Z − X dZ) / Z².
            out[i] = [camera.fx * (dp[0] - rx * dp[2]) / z, camera.fy * (dp[1] - ry * dp[2]) / z];
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Eye, Scene, SynthConfig, Tier};

    #[test]
    fn the_mask_is_exactly_where_a_moving_object_is_nearest() {
        let scene = Scene::new(SynthConfig::kitti_like(300, 3).with_tier(Tier::Hard));
        let k = scene.config().intrinsics;
        let mut masked = 0;
        for index in (0..300).step_by(30) {
            let pose = scene.pose(index, Eye::Left);
            let moment = Moment::new(scene.world(), scene.time_s(index), &pose, false, Detail::METERING);
            let still = Moment::new(scene.world(), scene.time_s(index), &pose, false, Detail::METERING)
                .without_traffic();
            let with = render_at(&moment, &pose, &k, None);
            let without = render_at(&still, &pose, &k, None);
            for i in 0..with.depth_m.len() {
                let (a, b) = (with.depth_m[i], without.depth_m[i]);
                if with.moving[i] {
                    masked += 1;
                    assert!(
                        a > 0.0 && (b == 0.0 || a < b),
                        "frame {index} pixel {i}: masked at {a} m, the street at {b} m"
                    );
                } else {
                    assert_eq!(
                        a.to_bits(),
                        b.to_bits(),
                        "frame {index} pixel {i}: unmasked but the depth moved"
                    );
                }
            }
        }
        // Traffic is in view on this stretch.
        assert!(masked > 50_000, "{masked} moving pixels in ten frames");
    }
}
