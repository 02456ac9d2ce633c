//! The street world: terrain following the path, a road along it, and buildings and clutter lining
//! both sides, all laid out deterministically from a seed.
//!
//! Coordinates are the trajectory's world frame, KITTI style: `y` points down, so the ground lies at
//! larger `y` than the camera. Every solid is a vertical box oriented along the road.

use geometry::Se3;

use crate::grid::Grid;
use crate::rng::Rng;
use crate::textures::{FACADE_STYLES, Palette};

/// Height of the camera above the road, metres (KITTI's camera height).
pub const CAMERA_HEIGHT_M: f64 = 1.65;

/// Half width of the driven road, metres; the camera drives on its centre line.
pub(crate) const ROAD_HALF_WIDTH_M: f32 = 6.0;
/// Outer edge of the sidewalk, metres from the centre line.
pub(crate) const SIDEWALK_EDGE_M: f32 = 8.5;
/// Road-distance value used where the road grid does not reach.
pub(crate) const FAR_FROM_ROAD_M: f32 = 1e3;

/// What a box is made of.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Material {
    Facade(u8),
    Car,
    Pole,
    Trunk,
    Canopy,
}

/// A vertical box: footprint centred at `(x, z)` with axes `u` (along `axis`) and `w` (across),
/// spanning world `y` from `y_top` (up, smaller) to `y_bottom`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Block {
    pub(crate) x: f32,
    pub(crate) z: f32,
    /// Unit direction of the `u` axis in the ground plane, `(x, z)`.
    pub(crate) axis: (f32, f32),
    pub(crate) half_u: f32,
    pub(crate) half_w: f32,
    pub(crate) y_top: f32,
    pub(crate) y_bottom: f32,
    /// World `y` of the ground at the centre: facade texture heights are measured from it.
    pub(crate) ground_y: f32,
    pub(crate) material: Material,
    /// Brightness factor of this block (paint, weathering).
    pub(crate) tone: f32,
    /// Texture offset along `u`, metres, so that neighbouring buildings do not line up.
    pub(crate) offset: f32,
}

impl Block {
    fn corners(&self) -> [(f64, f64); 4] {
        let (ax, az) = (f64::from(self.axis.0), f64::from(self.axis.1));
        let (hu, hw) = (f64::from(self.half_u), f64::from(self.half_w));
        let (cx, cz) = (f64::from(self.x), f64::from(self.z));
        // w axis = (az, -ax): to the right of the u axis.
        [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
            .map(|(su, sw)| (cx + su * hu * ax + sw * hw * az, cz + su * hu * az - sw * hw * ax))
    }

    fn bounding_radius(&self) -> f32 {
        self.half_u.hypot(self.half_w)
    }
}

/// The world a trajectory drives through.
pub struct World {
    pub(crate) blocks: Vec<Block>,
    /// World `y` of the ground at terrain vertices.
    pub(crate) terrain: Grid,
    /// Distance from the ground point to the path's centre line, metres.
    pub(crate) road_distance: Grid,
    /// Arc length along the path of the nearest centre-line point, metres.
    pub(crate) road_arc: Grid,
    pub(crate) palette: Palette,
}

/// Dense samples of the camera path on the ground plane.
struct PathSamples {
    /// `(x, y_ground, z)` every ≤ 0.5 m.
    points: Vec<[f64; 3]>,
    /// Arc length at each point, metres.
    arc: Vec<f64>,
}

/// How far the world extends beyond the first and last pose along their headings, metres: the
/// camera must see a street ahead, not the end of the world.
const PATH_EXTENSION_M: f64 = 150.0;

impl PathSamples {
    fn new(poses: &[Se3]) -> Self {
        let centre = |p: &Se3| {
            let t = p.translation.vector;
            [t.x, t.y + CAMERA_HEIGHT_M, t.z]
        };
        let forward = |p: &Se3| {
            let z = p.rotation * geometry::nalgebra::Vector3::z();
            let n = z.x.hypot(z.z).max(1e-9);
            [z.x / n, z.z / n]
        };
        let mut centres: Vec<[f64; 3]> = poses.iter().map(centre).collect();
        if let (Some(first), Some(last)) = (poses.first(), poses.last()) {
            let (a, fa) = (centre(first), forward(first));
            let (b, fb) = (centre(last), forward(last));
            centres.insert(0, [a[0] - PATH_EXTENSION_M * fa[0], a[1], a[2] - PATH_EXTENSION_M * fa[1]]);
            centres.push([b[0] + PATH_EXTENSION_M * fb[0], b[1], b[2] + PATH_EXTENSION_M * fb[1]]);
        }
        let mut points = Vec::new();
        let mut arc = Vec::new();
        let mut s = 0.0;
        for (i, &a) in centres.iter().enumerate() {
            let Some(&b) = centres.get(i + 1) else {
                points.push(a);
                arc.push(s);
                break;
            };
            let length = ((b[0] - a[0]).powi(2) + (b[2] - a[2]).powi(2)).sqrt();
            let steps = (length / 0.5).ceil().max(1.0) as usize;
            for k in 0..steps {
                let f = k as f64 / steps as f64;
                points.push([a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]), a[2] + f * (b[2] - a[2])]);
                arc.push(s + f * length);
            }
            s += length;
        }
        Self { points, arc }
    }

    fn bounds(&self) -> (f64, f64, f64, f64) {
        self.points.iter().fold((f64::MAX, f64::MIN, f64::MAX, f64::MIN), |(x0, x1, z0, z1), p| {
            (x0.min(p[0]), x1.max(p[0]), z0.min(p[2]), z1.max(p[2]))
        })
    }

    /// Position, unit tangent `(x, z)` and ground `y` at arc length `s`.
    fn at(&self, s: f64) -> ([f64; 2], [f64; 2], f64) {
        let i = self
            .arc
            .partition_point(|&a| a < s)
            .clamp(1, self.arc.len().max(2) - 1)
            .min(self.points.len() - 1);
        let (a, b) = (self.points[i - 1], self.points[i]);
        let span = (self.arc[i] - self.arc[i - 1]).max(1e-9);
        let f = ((s - self.arc[i - 1]) / span).clamp(0.0, 1.0);
        let pos = [a[0] + f * (b[0] - a[0]), a[2] + f * (b[2] - a[2])];
        // The tangent over ±3 m, so that a short kink does not turn a whole building.
        let back = self.point_at(s - 3.0);
        let ahead = self.point_at(s + 3.0);
        let (dx, dz) = (ahead[0] - back[0], ahead[1] - back[1]);
        let norm = dx.hypot(dz).max(1e-9);
        (pos, [dx / norm, dz / norm], a[1] + f * (b[1] - a[1]))
    }

    fn point_at(&self, s: f64) -> [f64; 2] {
        let i = self.arc.partition_point(|&a| a < s).min(self.points.len() - 1);
        [self.points[i][0], self.points[i][2]]
    }

    fn length(&self) -> f64 {
        self.arc.last().copied().unwrap_or(0.0)
    }
}

fn road_fields(path: &PathSamples) -> (Grid, Grid) {
    let (x0, x1, z0, z1) = path.bounds();
    let reach = 16.0;
    let mut distance = Grid::new(x0 - reach, x1 + reach, z0 - reach, z1 + reach, 0.5, FAR_FROM_ROAD_M);
    let mut arc = Grid::new(x0 - reach, x1 + reach, z0 - reach, z1 + reach, 0.5, 0.0);
    for k in 1..path.points.len() {
        let (a, b) = (path.points[k - 1], path.points[k]);
        let (ax, az, bx, bz) = (a[0], a[2], b[0], b[2]);
        let (dx, dz) = (bx - ax, bz - az);
        let len2 = dx * dx + dz * dz;
        let (is, js) = distance.window(0.5 * (ax + bx), 0.5 * (az + bz), reach + 0.5 * len2.sqrt());
        for j in js {
            for i in is.clone() {
                let (px, pz) = distance.position(i, j);
                let t =
                    if len2 > 0.0 { (((px - ax) * dx + (pz - az) * dz) / len2).clamp(0.0, 1.0) } else { 0.0 };
                let d = ((px - ax - t * dx).powi(2) + (pz - az - t * dz).powi(2)).sqrt() as f32;
                if d < distance.at(i, j) {
                    distance.set(i, j, d);
                    let s = path.arc[k - 1] + t * (path.arc[k] - path.arc[k - 1]);
                    arc.set(i, j, s as f32);
                }
            }
        }
    }
    (distance, arc)
}

fn terrain(path: &PathSamples) -> Grid {
    let (x0, x1, z0, z1) = path.bounds();
    let margin = 260.0;
    let mut heights = Grid::new(x0 - margin, x1 + margin, z0 - margin, z1 + margin, 4.0, 0.0);
    let (nx, nz) = heights.dims();
    let mut weight = vec![0.0f64; nx * nz];
    let mut sum = vec![0.0f64; nx * nz];
    let sigma = 8.0;
    let mut last = f64::NEG_INFINITY;
    for (p, &s) in path.points.iter().zip(&path.arc) {
        if s - last < 2.0 {
            continue;
        }
        last = s;
        let (is, js) = heights.window(p[0], p[2], 3.0 * sigma);
        for j in js {
            for i in is.clone() {
                let (vx, vz) = heights.position(i, j);
                let d2 = (vx - p[0]).powi(2) + (vz - p[2]).powi(2);
                let w = (-d2 / (2.0 * sigma * sigma)).exp();
                weight[j * nx + i] += w;
                sum[j * nx + i] += w * p[1];
            }
        }
    }
    let mut known: Vec<bool> = weight.iter().map(|&w| w > 1e-6).collect();
    for k in 0..nx * nz {
        if known[k] {
            heights.data[k] = (sum[k] / weight[k]) as f32;
        }
    }
    // Away from the path the terrain keeps the height of its nearest known neighbours.
    loop {
        let mut changed = false;
        let snapshot = known.clone();
        for j in 0..nz {
            for i in 0..nx {
                if snapshot[j * nx + i] {
                    continue;
                }
                let (mut total, mut count) = (0.0, 0);
                for (di, dj) in [(-1i64, 0i64), (1, 0), (0, -1), (0, 1)] {
                    let (ni, nj) = (i as i64 + di, j as i64 + dj);
                    if ni >= 0
                        && nj >= 0
                        && (ni as usize) < nx
                        && (nj as usize) < nz
                        && snapshot[nj as usize * nx + ni as usize]
                    {
                        total += heights.data[nj as usize * nx + ni as usize];
                        count += 1;
                    }
                }
                if count > 0 {
                    heights.data[j * nx + i] = total / count as f32;
                    known[j * nx + i] = true;
                    changed = true;
                }
            }
        }
        if !changed {
            break;
        }
    }
    heights
}

/// Separating-axis overlap test of two footprints (with `clearance` metres between them).
fn overlaps(a: &Block, b: &Block, clearance: f32) -> bool {
    let d = (a.x - b.x).hypot(a.z - b.z);
    if d > a.bounding_radius() + b.bounding_radius() + clearance {
        return false;
    }
    let (ca, cb) = (a.corners(), b.corners());
    for block in [a, b] {
        let (ax, az) = (f64::from(block.axis.0), f64::from(block.axis.1));
        for axis in [(ax, az), (az, -ax)] {
            let project = |c: &[(f64, f64); 4]| {
                c.iter().fold((f64::MAX, f64::MIN), |(lo, hi), p| {
                    let v = p.0 * axis.0 + p.1 * axis.1;
                    (lo.min(v), hi.max(v))
                })
            };
            let (a0, a1) = project(&ca);
            let (b0, b1) = project(&cb);
            if a1 + f64::from(clearance) < b0 || b1 + f64::from(clearance) < a0 {
                return false;
            }
        }
    }
    true
}

/// Blocks by coarse ground cell, for overlap checks while laying out.
struct Occupancy {
    cells: std::collections::HashMap<(i64, i64), Vec<usize>>,
}

impl Occupancy {
    const CELL: f32 = 16.0;

    fn keys(b: &Block) -> impl Iterator<Item = (i64, i64)> {
        let r = b.bounding_radius() + 2.0;
        let (i0, i1) = (((b.x - r) / Self::CELL).floor() as i64, ((b.x + r) / Self::CELL).floor() as i64);
        let (j0, j1) = (((b.z - r) / Self::CELL).floor() as i64, ((b.z + r) / Self::CELL).floor() as i64);
        (i0..=i1).flat_map(move |i| (j0..=j1).map(move |j| (i, j)))
    }

    fn collides(&self, blocks: &[Block], candidate: &Block, clearance: f32) -> bool {
        Self::keys(candidate).any(|key| {
            self.cells
                .get(&key)
                .is_some_and(|ids| ids.iter().any(|&id| overlaps(&blocks[id], candidate, clearance)))
        })
    }

    fn insert(&mut self, id: usize, b: &Block) {
        for key in Self::keys(b) {
            self.cells.entry(key).or_default().push(id);
        }
    }
}

struct Layout<'a> {
    path: &'a PathSamples,
    road: &'a Grid,
    terrain: &'a Grid,
    blocks: Vec<Block>,
    occupancy: Occupancy,
}

/// A box to place beside the path.
struct Candidate {
    /// Arc length of the footprint centre along the path, metres.
    s: f64,
    /// `1` for the right of the path, `-1` for the left.
    side: f64,
    /// Distance of the footprint centre from the centre line, metres.
    lateral: f64,
    half_u: f32,
    half_w: f32,
    /// Top and bottom heights above the ground, metres (negative bottom: buried).
    top: f32,
    bottom: f32,
    material: Material,
    tone: f32,
    offset: f32,
    /// Every footprint point keeps this distance from the centre line, metres.
    min_road: f32,
    /// Whether it must not overlap what is placed already.
    exclusive: bool,
}

impl Layout<'_> {
    /// Places a candidate when it keeps clear of the road (and, if exclusive, of other blocks).
    fn try_place(&mut self, c: &Candidate) -> bool {
        let (pos, tangent, _) = self.path.at(c.s);
        let right = [tangent[1], -tangent[0]];
        let (x, z) = (pos[0] + c.side * c.lateral * right[0], pos[1] + c.side * c.lateral * right[1]);
        let ground_y = self.terrain.sample(x, z, 0.0);
        let block = Block {
            x: x as f32,
            z: z as f32,
            axis: (tangent[0] as f32, tangent[1] as f32),
            half_u: c.half_u,
            half_w: c.half_w,
            y_top: ground_y - c.top,
            y_bottom: ground_y - c.bottom,
            ground_y,
            material: c.material,
            tone: c.tone,
            offset: c.offset,
        };
        let corners = block.corners();
        let mut probes: Vec<(f64, f64)> = corners.to_vec();
        for k in 0..4 {
            let (a, b) = (corners[k], corners[(k + 1) % 4]);
            for f in [0.25, 0.5, 0.75] {
                probes.push((a.0 + f * (b.0 - a.0), a.1 + f * (b.1 - a.1)));
            }
        }
        probes.push((x, z));
        if probes.iter().any(|&(px, pz)| self.road.sample(px, pz, FAR_FROM_ROAD_M) < c.min_road) {
            return false;
        }
        if c.exclusive && self.occupancy.collides(&self.blocks, &block, 0.3) {
            return false;
        }
        let id = self.blocks.len();
        self.occupancy.insert(id, &block);
        self.blocks.push(block);
        true
    }
}

impl World {
    /// Lays out a world around the camera path `poses` (`world_from_camera`, KITTI-style axes).
    pub fn new(poses: &[Se3], seed: u64) -> Self {
        let path = PathSamples::new(poses);
        let (road_distance, road_arc) = road_fields(&path);
        let terrain = terrain(&path);
        let palette = Palette::new(seed);
        let mut layout = Layout {
            path: &path,
            road: &road_distance,
            terrain: &terrain,
            blocks: Vec::new(),
            occupancy: Occupancy { cells: Default::default() },
        };
        let mut rng = Rng::new(seed);
        let length = path.length();
        for (side_index, side) in [-1.0, 1.0].into_iter().enumerate() {
            let facade =
                |rng: &mut Rng, s: f64, width: f64, depth: f64, setback: f64, height: f64, min_road: f32| {
                    Candidate {
                        s: s + 0.5 * width,
                        side,
                        lateral: setback + 0.5 * depth,
                        half_u: 0.5 * width as f32,
                        half_w: 0.5 * depth as f32,
                        top: height as f32,
                        bottom: -3.0,
                        material: Material::Facade((rng.next_u64() % FACADE_STYLES as u64) as u8),
                        tone: rng.range(0.72, 1.2) as f32,
                        offset: rng.range(0.0, 40.0) as f32,
                        min_road,
                        exclusive: true,
                    }
                };
            // Front row of buildings, with gaps.
            let mut s = rng.range(-4.0, 4.0);
            while s < length + 10.0 {
                let (width, depth) = (rng.range(8.0, 22.0), rng.range(8.0, 16.0));
                let setback = f64::from(SIDEWALK_EDGE_M) + rng.range(0.2, 5.0);
                let height = rng.range(6.5, 24.0);
                let candidate = facade(&mut rng, s, width, depth, setback, height, SIDEWALK_EDGE_M - 0.2);
                let placed = layout.try_place(&candidate);
                let gap = if rng.chance(0.15) { rng.range(8.0, 18.0) } else { rng.range(0.0, 3.0) };
                s += if placed { width + gap } else { 2.0 };
            }
            // A taller back row, seen above and between the front one.
            let mut s = rng.range(0.0, 10.0);
            while s < length + 10.0 {
                let (width, depth) = (rng.range(12.0, 30.0), rng.range(10.0, 20.0));
                let setback = f64::from(SIDEWALK_EDGE_M) + rng.range(22.0, 34.0);
                let height = rng.range(14.0, 38.0);
                let candidate = facade(&mut rng, s, width, depth, setback, height, SIDEWALK_EDGE_M + 8.0);
                s += if layout.try_place(&candidate) { width + rng.range(0.0, 6.0) } else { 3.0 };
            }
            let small =
                |s: f64, lateral: f64, half: (f32, f32), span: (f32, f32), material, tone, min_road| {
                    Candidate {
                        s,
                        side,
                        lateral,
                        half_u: half.0,
                        half_w: half.1,
                        top: span.0,
                        bottom: span.1,
                        material,
                        tone,
                        offset: (s * 0.37).fract() as f32 * 9.0,
                        min_road,
                        exclusive: true,
                    }
                };
            // Parked cars on the road edge, poles and trees on the sidewalk.
            let mut s = rng.range(0.0, 8.0);
            while s < length {
                if rng.chance(0.45) {
                    let tone = rng.range(0.3, 1.6) as f32;
                    // Every car its own size and parking offset, as on a real street: identical
                    // cars at identical offsets make places look alike to place recognition.
                    // Drawn from a hash of the car's place, not the layout's generator, so the
                    // rest of the street stays where it was.
                    let draw = |k: u64, lo: f32, hi: f32| {
                        lo + (hi - lo) * crate::rng::hash_unit(&[seed, side_index as u64, s.to_bits(), k])
                    };
                    let half_length = draw(0, 1.9, 2.45);
                    let half_width = draw(1, 0.82, 1.0);
                    let height = draw(2, 1.4, 1.9);
                    let lateral = 4.9 + f64::from(draw(3, -0.25, 0.25));
                    layout.try_place(&small(
                        s,
                        lateral,
                        (half_length, half_width),
                        (height, -0.05),
                        Material::Car,
                        tone,
                        3.9,
                    ));
                }
                s += rng.range(5.5, 9.0);
            }
            let mut s = rng.range(0.0, 20.0) + 7.0 * side_index as f64;
            while s < length {
                let top = rng.range(5.0, 7.5) as f32;
                layout.try_place(&small(s, 6.7, (0.1, 0.1), (top, -0.5), Material::Pole, 1.0, 6.3));
                s += rng.range(18.0, 32.0);
            }
            let mut s = rng.range(0.0, 12.0);
            while s < length {
                if rng.chance(0.55) {
                    let tone = rng.range(0.8, 1.2) as f32;
                    if layout.try_place(&small(s, 7.4, (0.18, 0.18), (3.2, -0.5), Material::Trunk, tone, 6.8))
                    {
                        let half = rng.range(1.2, 1.9) as f32;
                        let top = rng.range(5.5, 7.5) as f32;
                        // The canopy hangs over its own trunk and the sidewalk.
                        let canopy = Candidate {
                            exclusive: false,
                            ..small(s, 7.4, (half, half), (top, 3.0), Material::Canopy, tone, 5.4)
                        };
                        layout.try_place(&canopy);
                    }
                }
                s += rng.range(9.0, 16.0);
            }
        }
        let blocks = layout.blocks;
        Self { blocks, terrain, road_distance, road_arc, palette }
    }

    /// Number of solid boxes (buildings and clutter).
    pub fn block_count(&self) -> usize {
        self.blocks.len()
    }

    /// World `y` of the ground under `(x, z)`.
    pub fn ground_y(&self, x: f64, z: f64) -> f64 {
        f64::from(self.terrain.sample(x, z, 0.0))
    }
}
