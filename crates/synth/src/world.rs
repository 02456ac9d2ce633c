//! The street world: terrain following the path, a road along it, and buildings and clutter lining
//! both sides, all laid out deterministically from a seed.
//!
//! Coordinates are the trajectory's world frame, KITTI style: `y` points down, so the ground lies at
//! larger `y` than the camera. Every solid is a vertical box oriented along the road.

use geometry::Se3;

use crate::actors::{self, Actor, ParkedCar, TrafficSite};
use crate::grid::Grid;
use crate::layout::{Layout, lay_out_street};
use crate::options::WorldOptions;
use crate::textures::Palette;
use crate::tunnel::Tunnel;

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
    /// The clean tier's tree crown: an opaque box.
    Canopy,
    /// A cluster of leaves that lets the background through (foliage).
    Crown,
    /// A hedge: leaves, dense but ragged at the top (foliage).
    Hedge,
    /// Concrete of a tunnel: its deck and walls.
    Concrete,
    /// A tunnel's ceiling lamp: emits light.
    Lamp,
    Cyclist,
    Pedestrian,
}

impl Material {
    /// Whether its faces are alpha-tested (leaves): the background shows through, and its back
    /// faces are seen through the holes of its front ones.
    pub(crate) fn is_cutout(self) -> bool {
        matches!(self, Self::Crown | Self::Hedge)
    }

    /// Whether boxes of it are seen from below (a tunnel's deck and lamps); the rest stand on
    /// the ground, and their undersides are never in view.
    pub(crate) fn is_seen_from_below(self) -> bool {
        matches!(self, Self::Concrete | Self::Lamp)
    }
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
    /// Seed of this instance's own variation (windows, paint, leaves) where the world has no
    /// exact repeats.
    pub(crate) variant: u32,
}

impl Block {
    pub(crate) fn corners(&self) -> [(f64, f64); 4] {
        let (ax, az) = (f64::from(self.axis.0), f64::from(self.axis.1));
        let (hu, hw) = (f64::from(self.half_u), f64::from(self.half_w));
        let (cx, cz) = (f64::from(self.x), f64::from(self.z));
        // w axis = (az, -ax): to the right of the u axis.
        [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
            .map(|(su, sw)| (cx + su * hu * ax + sw * hw * az, cz + su * hu * az - sw * hw * ax))
    }

    pub(crate) fn bounding_radius(&self) -> f32 {
        self.half_u.hypot(self.half_w)
    }
}

/// The world a trajectory drives through.
pub struct World {
    /// The boxes that stand still.
    pub(crate) blocks: Vec<Block>,
    /// What moves.
    pub(crate) actors: Vec<Actor>,
    pub(crate) tunnels: Vec<Tunnel>,
    pub(crate) path: PathSamples,
    /// Unit vector toward the sun (world, y down) when the sun casts shadows.
    pub(crate) sun: Option<[f32; 3]>,
    /// Whether instances vary (windows, cars): no exact repeats.
    pub(crate) unique: bool,
    /// Whether surfaces are rough (car glass reflects the street).
    pub(crate) rough: bool,
    /// World `y` of the ground at terrain vertices.
    pub(crate) terrain: Grid,
    /// Distance from the ground point to the path's centre line, metres.
    pub(crate) road_distance: Grid,
    /// Arc length along the path of the nearest centre-line point, metres.
    pub(crate) road_arc: Grid,
    pub(crate) palette: Palette,
}

/// Dense samples of the camera path on the ground plane.
pub(crate) struct PathSamples {
    /// `(x, y_ground, z)` every ≤ 0.5 m.
    points: Vec<[f64; 3]>,
    /// Arc length at each point, metres.
    arc: Vec<f64>,
}

/// How far the world extends beyond the first and last pose along their headings, metres: the
/// camera must see a street ahead, not the end of the world.
pub(crate) const PATH_EXTENSION_M: f64 = 150.0;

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
    pub(crate) fn at(&self, s: f64) -> ([f64; 2], [f64; 2], f64) {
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

    pub(crate) fn length(&self) -> f64 {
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

impl World {
    /// Lays out the clean tier's world around the camera path `poses` (`world_from_camera`,
    /// KITTI-style axes).
    pub fn new(poses: &[Se3], seed: u64) -> Self {
        Self::with_options(poses, 10.0, seed, &WorldOptions::default())
    }

    /// Lays out a world with `options` around the camera path `poses` driven at `rate_hz`
    /// frames a second (traffic keeps clear of the camera at the frames' times).
    pub fn with_options(poses: &[Se3], rate_hz: f64, seed: u64, options: &WorldOptions) -> Self {
        let path = PathSamples::new(poses);
        let (road_distance, road_arc) = road_fields(&path);
        let terrain = terrain(&path);
        let palette = Palette::new(seed, options);
        let mut layout = Layout::new(&path, &road_distance, &terrain, seed);
        let parked = lay_out_street(&mut layout, seed, options, palette.facades.len());
        let tunnels = if options.tunnels { layout.dig_tunnels() } else { Vec::new() };
        if options.foliage {
            layout.plant_hedges();
        }
        let actors = match options.traffic {
            None => Vec::new(),
            Some(traffic) => {
                let (actors, pulled) = {
                    let blocked = |b: &Block| layout.collides(b, 0.1);
                    let parked: Vec<ParkedCar> =
                        parked.into_iter().filter(|p| layout.stands(p.block)).collect();
                    actors::generate(&TrafficSite {
                        path: &path,
                        poses,
                        rate_hz,
                        seed,
                        density: traffic.density,
                        blocked: &blocked,
                        parked: &parked,
                    })
                };
                layout.remove(&pulled);
                actors
            }
        };
        let blocks = layout.standing();
        Self {
            blocks,
            actors,
            tunnels,
            path,
            sun: options.sun.map(|s| s.direction()),
            unique: options.unique,
            rough: options.rough,
            terrain,
            road_distance,
            road_arc,
            palette,
        }
    }

    /// Number of static boxes (buildings and clutter).
    pub fn block_count(&self) -> usize {
        self.blocks.len()
    }

    /// Number of moving objects over the whole sequence.
    pub fn actor_count(&self) -> usize {
        self.actors.len()
    }

    /// Number of tunnels.
    pub fn tunnel_count(&self) -> usize {
        self.tunnels.len()
    }

    /// World `y` of the ground under `(x, z)`.
    pub fn ground_y(&self, x: f64, z: f64) -> f64 {
        f64::from(self.terrain.sample(x, z, 0.0))
    }

    /// Whether world point `point` (metres, the trajectory's frame) lies under a tunnel's deck.
    pub fn under_tunnel(&self, point: [f64; 3]) -> bool {
        self.daylight(point.map(|v| v as f32)) < 1.0
    }

    /// Fraction of the open sky's light that reaches `p` (less inside a tunnel).
    pub(crate) fn daylight(&self, p: [f32; 3]) -> f32 {
        self.tunnels.iter().map(|t| t.daylight(p)).fold(1.0, f32::min)
    }
}
