//! Laying out a street along the path: candidates placed where they keep clear of every road
//! and (if they must) of what stands already, the clean tier's rows of buildings, parked cars,
//! poles and trees, and what the hard tier's options add (crowns of leaves, hedges, tunnels).

use crate::actors::ParkedCar;
use crate::grid::Grid;
use crate::options::WorldOptions;
use crate::rng::{Rng, hash, hash_unit};
use crate::textures::FACADE_STYLES;
use crate::tunnel::{self, Tunnel};
use crate::world::{Block, FAR_FROM_ROAD_M, Material, PATH_EXTENSION_M, PathSamples, SIDEWALK_EDGE_M};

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

    fn erase(&mut self, id: usize, b: &Block) {
        for key in Self::keys(b) {
            if let Some(ids) = self.cells.get_mut(&key) {
                ids.retain(|&i| i != id);
            }
        }
    }
}

/// A street being laid out: the blocks placed so far, and an index of them for overlap checks.
pub(crate) struct Layout<'a> {
    path: &'a PathSamples,
    road: &'a Grid,
    terrain: &'a Grid,
    seed: u64,
    blocks: Vec<Block>,
    /// Blocks taken away (by a tunnel's site, or pulling out into traffic), by index.
    removed: Vec<bool>,
    occupancy: Occupancy,
}

/// A box to place beside the path.
#[derive(Clone, Copy)]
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

impl<'a> Layout<'a> {
    pub(crate) fn new(path: &'a PathSamples, road: &'a Grid, terrain: &'a Grid, seed: u64) -> Self {
        Self {
            path,
            road,
            terrain,
            seed,
            blocks: Vec::new(),
            removed: Vec::new(),
            occupancy: Occupancy { cells: Default::default() },
        }
    }

    /// Whether a footprint overlaps a standing block (with `clearance` metres between them).
    pub(crate) fn collides(&self, block: &Block, clearance: f32) -> bool {
        self.occupancy.collides(&self.blocks, block, clearance)
    }

    /// Whether block `id` still stands.
    pub(crate) fn stands(&self, id: usize) -> bool {
        !self.removed[id]
    }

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
            variant: (hash(&[self.seed, 0x5EED, self.blocks.len() as u64]) >> 32) as u32,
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
        self.push(block);
        true
    }

    fn push(&mut self, block: Block) {
        self.occupancy.insert(self.blocks.len(), &block);
        self.blocks.push(block);
        self.removed.push(false);
    }

    /// Takes blocks away (indices stay valid until [`Layout::standing`]).
    pub(crate) fn remove(&mut self, ids: &[usize]) {
        for &id in ids {
            self.removed[id] = true;
            self.occupancy.erase(id, &self.blocks[id]);
        }
    }

    /// The blocks still standing, in layout order.
    pub(crate) fn standing(self) -> Vec<Block> {
        self.blocks.into_iter().zip(self.removed).filter(|(_, removed)| !removed).map(|(b, _)| b).collect()
    }

    /// A tree's crown of leaves in place of the clean tier's canopy box: the box itself and two to
    /// four smaller clusters around it, each tree its own (drawn from a hash of its place).
    fn grow_crown(&mut self, canopy: &Candidate) {
        let key = [self.seed, 0xC0, canopy.s.to_bits(), canopy.side.to_bits()];
        let draw = |k: u64, lo: f64, hi: f64| {
            lo + (hi - lo) * f64::from(hash_unit(&[key[0], key[1], key[2], key[3], k]))
        };
        self.try_place(&Candidate { material: Material::Crown, ..*canopy });
        let blobs = 2 + hash(&key) % 3;
        for b in 0..blobs {
            let half = (f64::from(canopy.half_u) * draw(4 * b, 0.45, 0.8)) as f32;
            let lift = draw(4 * b + 1, -0.8, 0.9) as f32;
            let blob = Candidate {
                s: canopy.s + draw(4 * b + 2, -1.1, 1.1),
                lateral: canopy.lateral + draw(4 * b + 3, -0.9, 0.9),
                half_u: half,
                half_w: half,
                top: (canopy.top + lift).min(canopy.top + 0.6),
                bottom: (canopy.top + lift - 2.0 * half).max(canopy.bottom - 0.4),
                material: Material::Crown,
                ..*canopy
            };
            if blob.top > blob.bottom + 0.3 {
                self.try_place(&blob);
            }
        }
    }

    /// Hedges behind the sidewalks, where buildings stand back far enough.
    pub(crate) fn plant_hedges(&mut self) {
        let mut rng = Rng::new(hash(&[self.seed, 0x4ED6E]));
        let length = self.path.length();
        for side in [-1.0, 1.0] {
            let mut s = rng.range(0.0, 20.0);
            while s < length {
                let half_u = rng.range(1.5, 6.0) as f32;
                let half_w = rng.range(0.35, 0.5) as f32;
                let hedge = Candidate {
                    s,
                    side,
                    lateral: f64::from(SIDEWALK_EDGE_M) + 0.1 + f64::from(half_w),
                    half_u,
                    half_w,
                    top: rng.range(0.9, 1.7) as f32,
                    bottom: -0.3,
                    material: Material::Hedge,
                    tone: rng.range(0.8, 1.2) as f32,
                    offset: rng.range(0.0, 10.0) as f32,
                    min_road: SIDEWALK_EDGE_M,
                    exclusive: true,
                };
                self.try_place(&hedge);
                s += 2.0 * f64::from(half_u) + rng.range(4.0, 30.0);
            }
        }
    }

    /// Tunnels on straight road that no other street crosses, from 30 % of the driven path on
    /// and then every 900 m; what stood on their sites gives way.
    pub(crate) fn dig_tunnels(&mut self) -> Vec<Tunnel> {
        let (start, end) = (PATH_EXTENSION_M, self.path.length() - PATH_EXTENSION_M);
        let mut tunnels = Vec::new();
        let mut s = start + 0.3 * (end - start);
        while s + tunnel::LENGTH_M < end {
            let road = self.road;
            let clear =
                |t: &Tunnel| t.wall_probes().iter().all(|&(x, z)| road.sample(x, z, FAR_FROM_ROAD_M) > 7.9);
            match Tunnel::along(self.path, s).filter(clear) {
                Some(tunnel) => {
                    tunnels.push(tunnel);
                    s += 900.0;
                }
                None => s += 10.0,
            }
        }
        for tunnel in &tunnels {
            let doomed: Vec<usize> = (0..self.blocks.len())
                .filter(|&i| !self.removed[i] && tunnel.overlaps(&self.blocks[i]))
                .collect();
            self.remove(&doomed);
            let variant = (hash(&[self.seed, 0x7E, self.blocks.len() as u64]) >> 32) as u32;
            for block in tunnel.blocks(variant) {
                self.push(block);
            }
        }
        tunnels
    }
}

/// The clean tier's street (both rows of buildings, parked cars, poles, trees), with the options
/// that change what is laid out (foliage, facade styles); returns the parked cars on the right.
/// The layout's generator draws the same numbers whatever the options, so that every option
/// keeps the street where the clean tier has it.
pub(crate) fn lay_out_street(
    layout: &mut Layout<'_>,
    seed: u64,
    options: &WorldOptions,
    styles: usize,
) -> Vec<ParkedCar> {
    let mut rng = Rng::new(seed);
    let length = layout.path.length();
    let mut parked: Vec<(usize, f64, f64, f64)> = Vec::new();
    for (side_index, side) in [-1.0, 1.0].into_iter().enumerate() {
        let facade =
            |rng: &mut Rng, s: f64, width: f64, depth: f64, setback: f64, height: f64, min_road: f32| {
                let mut style = (rng.next_u64() % FACADE_STYLES as u64) as u8;
                if options.unique {
                    style = (hash(&[seed, 0xFACADE, side_index as u64, s.to_bits()]) % styles as u64) as u8;
                }
                Candidate {
                    s: s + 0.5 * width,
                    side,
                    lateral: setback + 0.5 * depth,
                    half_u: 0.5 * width as f32,
                    half_w: 0.5 * depth as f32,
                    top: height as f32,
                    bottom: -3.0,
                    material: Material::Facade(style),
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
            |s: f64, lateral: f64, half: (f32, f32), span: (f32, f32), material, tone, min_road| Candidate {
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
                    lo + (hi - lo) * hash_unit(&[seed, side_index as u64, s.to_bits(), k])
                };
                let half_length = draw(0, 1.9, 2.45);
                let half_width = draw(1, 0.82, 1.0);
                let height = draw(2, 1.4, 1.9);
                let lateral = 4.9 + f64::from(draw(3, -0.25, 0.25));
                let car =
                    small(s, lateral, (half_length, half_width), (height, -0.05), Material::Car, tone, 3.9);
                if layout.try_place(&car) && side > 0.0 {
                    parked.push((layout.blocks.len() - 1, s, lateral, f64::from(half_length)));
                }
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
                if layout.try_place(&small(s, 7.4, (0.18, 0.18), (3.2, -0.5), Material::Trunk, tone, 6.8)) {
                    let half = rng.range(1.2, 1.9) as f32;
                    let top = rng.range(5.5, 7.5) as f32;
                    // The canopy hangs over its own trunk and the sidewalk.
                    let canopy = Candidate {
                        exclusive: false,
                        ..small(s, 7.4, (half, half), (top, 3.0), Material::Canopy, tone, 5.4)
                    };
                    if options.foliage {
                        layout.grow_crown(&canopy);
                    } else {
                        layout.try_place(&canopy);
                    }
                }
            }
            s += rng.range(9.0, 16.0);
        }
    }
    // The gap from each parked car to the next one ahead of it on the right.
    (0..parked.len())
        .map(|k| {
            let (block, s, lateral, half) = parked[k];
            let gap_ahead_m = parked.get(k + 1).map_or(f64::INFINITY, |next| next.1 - next.3 - s - half);
            ParkedCar { block, s, lateral, gap_ahead_m }
        })
        .collect()
}
