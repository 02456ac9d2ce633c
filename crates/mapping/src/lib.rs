//! Local mapping, after ORB-SLAM2's `LocalMapping`: each new keyframe is processed in turn —
//! recent map points culled, new points created from stereo keypoints matched in neighbouring
//! keyframes, duplicates fused with the neighbours', the covisible window bundle-adjusted with its
//! neighbours held fixed, and redundant keyframes culled.
//!
//! [`LocalMapper::process`] does all of it for one keyframe on a `&mut Map`; the facade calls it
//! after each keyframe (lock-step, deterministic) or from its own thread.
//!
//! Differences from ORB-SLAM2, on purpose or for now:
//! - New points: ORB-SLAM2 matches the new keyframe with each neighbour by bag-of-words and the
//!   epipolar constraint, then triangulates (or takes the stereo depth when the parallax is low).
//!   Here a stereo keypoint without a point is projected into each neighbour with its own depth and
//!   matched there by descriptor in a small window; the point keeps the stereo depth of the new
//!   keyframe and local BA refines it. Monocular keypoints are not triangulated yet.
//! - Local BA runs to completion (ORB-SLAM2's can be interrupted by a new keyframe).

use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use bundle_adjust::ba::{BaObservation, Problem, solve_rejecting_outliers};
use geometry::Pinhole;
use geometry::nalgebra::Point3;
use map::{Feature, KeyFrameId, Map, MapPointId, SharedMap, Window};

/// Descriptor distance for accepting a match (ORB-SLAM2's `TH_LOW`).
pub const TH_LOW: u32 = 50;

/// The camera as local mapping needs it.
#[derive(Clone, Debug, PartialEq)]
pub struct MapperCamera {
    /// Left camera.
    pub camera: Pinhole,
    /// Stereo baseline times fx, pixel·metres.
    pub bf: f64,
    /// Close/far depth threshold, metres (`ThDepth · baseline`).
    pub close_depth_m: f64,
    /// Scale of each pyramid level.
    pub scales: Vec<f32>,
    /// Image width and height, pixels.
    pub size: (usize, usize),
}

/// Thresholds (ORB-SLAM2's stereo values by default).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MappingConfig {
    /// Neighbours searched for new points and fused with (ORB-SLAM2 stereo: 10).
    pub neighbours: usize,
    /// Second-order neighbours per neighbour for fusion (5).
    pub second_neighbours: usize,
    /// Search radius of fusion at level 0, pixels, scaled by the level (3).
    pub fuse_radius: f32,
    /// Levenberg–Marquardt iterations of local BA before and after removing outliers (5, 10).
    pub ba_iterations: (usize, usize),
    /// A keyframe whose close points are this redundant is culled (0.9).
    pub redundancy: f64,
    /// Run local BA (off only to measure what it brings).
    pub local_ba: bool,
}

impl Default for MappingConfig {
    fn default() -> Self {
        Self {
            neighbours: 10,
            second_neighbours: 5,
            fuse_radius: 3.0,
            ba_iterations: (5, 10),
            redundancy: 0.9,
            local_ba: true,
        }
    }
}

/// What processing one keyframe did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MappingReport {
    /// Recent points erased by culling.
    pub culled_points: usize,
    /// Points created from stereo keypoints matched in neighbours.
    pub created_points: usize,
    /// Observations added or points merged by fusion.
    pub fused: usize,
    /// Free keyframes and points of the local BA.
    pub ba_keyframes: usize,
    /// Points of the local BA.
    pub ba_points: usize,
    /// Observations dropped as BA outliers.
    pub ba_outliers: usize,
    /// Keyframes erased as redundant.
    pub culled_keyframes: usize,
    /// Wall time of the whole step, milliseconds.
    pub total_ms: f64,
    /// Of which local BA, milliseconds.
    pub ba_ms: f64,
}

/// Local mapping state carried from keyframe to keyframe.
pub struct LocalMapper {
    camera: MapperCamera,
    config: MappingConfig,
    /// When raised, a local BA in progress ends at its next iteration (the run is stopping).
    abort: Option<Arc<AtomicBool>>,
    /// Points created in the last keyframes, still on probation.
    recent: VecDeque<MapPointId>,
}

fn hamming(a: &[u8; 32], b: &[u8; 32]) -> u32 {
    a.chunks_exact(8)
        .zip(b.chunks_exact(8))
        .map(|(x, y)| {
            let x = u64::from_le_bytes(x.try_into().unwrap_or([0; 8]));
            let y = u64::from_le_bytes(y.try_into().unwrap_or([0; 8]));
            (x ^ y).count_ones()
        })
        .sum()
}

/// Keypoints of a keyframe bucketed in 32-pixel cells for window searches.
struct Grid {
    cell: f32,
    cols: usize,
    rows: usize,
    cells: Vec<Vec<usize>>,
}

impl Grid {
    const CELL: f32 = 32.0;

    fn new(features: &[Feature], size: (usize, usize)) -> Self {
        let cols = (size.0 as f32 / Self::CELL).ceil().max(1.0) as usize;
        let rows = (size.1 as f32 / Self::CELL).ceil().max(1.0) as usize;
        let mut cells = vec![Vec::new(); cols * rows];
        for (i, f) in features.iter().enumerate() {
            let (cx, cy) = ((f.x / Self::CELL) as usize, (f.y / Self::CELL) as usize);
            if cx < cols && cy < rows {
                cells[cy * cols + cx].push(i);
            }
        }
        Self { cell: Self::CELL, cols, rows, cells }
    }

    /// Keypoints within `radius` of `(x, y)`.
    fn near<'a>(
        &'a self,
        features: &'a [Feature],
        x: f32,
        y: f32,
        radius: f32,
    ) -> impl Iterator<Item = usize> + 'a {
        let clamp = |v: f32, n: usize| (v / self.cell).floor().clamp(0.0, (n - 1) as f32) as usize;
        let (x0, x1) = (clamp(x - radius, self.cols), clamp(x + radius, self.cols));
        let (y0, y1) = (clamp(y - radius, self.rows), clamp(y + radius, self.rows));
        (y0..=y1).flat_map(move |cy| (x0..=x1).map(move |cx| cy * self.cols + cx)).flat_map(move |c| {
            self.cells[c].iter().copied().filter(move |&i| {
                let f = &features[i];
                (f.x - x).abs() <= radius && (f.y - y).abs() <= radius
            })
        })
    }
}

impl LocalMapper {
    /// A mapper for `camera`.
    pub fn new(camera: MapperCamera, config: MappingConfig) -> Self {
        Self { camera, config, abort: None, recent: VecDeque::new() }
    }

    /// The same mapper, its local BAs cut short (at the next iteration) whenever `flag` is up:
    /// ORB-SLAM2's BA abort, used here to stop a run promptly.
    pub fn with_abort(mut self, flag: Arc<AtomicBool>) -> Self {
        self.abort = Some(flag);
        self
    }

    /// Processes a new keyframe; the map must already hold it with its tracked observations and
    /// the points tracking created for it.
    pub fn process(&mut self, map: &mut Map, keyframe: KeyFrameId) -> MappingReport {
        let start = Instant::now();
        let mut report = MappingReport::default();
        if map.keyframe(keyframe).is_none() {
            return report;
        }
        self.prepare(map, keyframe, &mut report);
        if self.config.local_ba && map.keyframe_count() > 2 {
            let ba_start = Instant::now();
            (report.ba_keyframes, report.ba_points, report.ba_outliers) = self.local_ba(map, keyframe);
            report.ba_ms = ba_start.elapsed().as_secs_f64() * 1e3;
        }
        report.culled_keyframes = self.cull_keyframes(map, keyframe);
        report.total_ms = start.elapsed().as_secs_f64() * 1e3;
        report
    }

    /// [`LocalMapper::process`] on a map shared with a tracking thread: the write lock is held
    /// for the map edits, not for the bundle adjustment, which works on a copy of its window and
    /// writes the result back.
    pub fn process_shared(&mut self, map: &SharedMap, keyframe: KeyFrameId) -> MappingReport {
        let start = Instant::now();
        let mut report = MappingReport::default();
        let window = {
            let mut m = map.write();
            if m.keyframe(keyframe).is_none() {
                return report;
            }
            self.prepare(&mut m, keyframe, &mut report);
            if self.config.local_ba && m.keyframe_count() > 2 {
                Window::local(&m, keyframe, &self.camera.scales)
            } else {
                None
            }
        };
        if let Some(mut window) = window {
            let ba_start = Instant::now();
            let inliers = self.optimize(&mut window);
            let mut m = map.write();
            (report.ba_keyframes, report.ba_points, report.ba_outliers) =
                Self::apply(&mut m, &window, &inliers);
            report.ba_ms = ba_start.elapsed().as_secs_f64() * 1e3;
        }
        report.culled_keyframes = self.cull_keyframes(&mut map.write(), keyframe);
        report.total_ms = start.elapsed().as_secs_f64() * 1e3;
        report
    }

    /// The map edits before local BA: connections, point culling, new points, fusion.
    fn prepare(&mut self, map: &mut Map, keyframe: KeyFrameId, report: &mut MappingReport) {
        let _ = map.update_connections(keyframe);
        report.culled_points = self.cull_points(map, keyframe);
        if let Some(kf) = map.keyframe(keyframe) {
            for (_, p) in kf.points() {
                if map.point(p).is_some_and(|mp| mp.reference == keyframe) {
                    self.recent.push_back(p);
                }
            }
        }
        // Both steps search the same neighbours; a keyframe's features never change, so each grid
        // is built once for both.
        let neighbours = self.neighbours(map, keyframe);
        let mut grids = BTreeMap::new();
        report.created_points = self.create_points(map, keyframe, &neighbours, &mut grids);
        report.fused = self.fuse(map, keyframe, &neighbours, &mut grids);
    }

    /// ORB-SLAM2's `MapPointCulling`: a recent point goes when fewer than a quarter of the frames
    /// that had it in view matched it, or when two keyframes after its creation it is still seen
    /// by one keyframe only (observations ≤ 3, stereo counting twice); after three keyframes it is
    /// no longer on probation.
    fn cull_points(&mut self, map: &mut Map, current: KeyFrameId) -> usize {
        let mut culled = 0;
        let mut kept = VecDeque::with_capacity(self.recent.len());
        while let Some(p) = self.recent.pop_front() {
            let Some(mp) = map.point(p) else { continue };
            let age = current.saturating_sub(mp.reference);
            let found_ratio = f64::from(mp.found) / f64::from(mp.visible.max(1));
            if found_ratio < 0.25 || (age >= 2 && map.weighted_observations(p) <= 3) {
                let _ = map.erase_point(p);
                culled += 1;
            } else if age < 3 {
                kept.push_back(p);
            }
        }
        self.recent = kept;
        culled
    }

    /// The neighbours to search: the best covisible keyframes, or the latest ones while the
    /// covisibility graph is still thin.
    fn neighbours(&self, map: &Map, keyframe: KeyFrameId) -> Vec<KeyFrameId> {
        let mut out = map.covisible(keyframe, self.config.neighbours);
        if out.len() < self.config.neighbours {
            for k in map.keyframe_ids().filter(|&k| k < keyframe).collect::<Vec<_>>().into_iter().rev() {
                if out.len() >= self.config.neighbours {
                    break;
                }
                if !out.contains(&k) {
                    out.push(k);
                }
            }
        }
        out
    }

    /// The best unmatched-or-any keypoint of `target` for a point at `position` with `descriptor`
    /// seen at `octave`, and the keypoint's current point: projection, window, level, stereo and
    /// χ² checks as ORB-SLAM2's `Fuse`.
    fn find_in(
        &self,
        map: &Map,
        grid: &Grid,
        target: KeyFrameId,
        position: &Point3<f64>,
        descriptor: &[u8; 32],
    ) -> Option<(usize, Option<MapPointId>)> {
        let kf = map.keyframe(target)?;
        let p = kf.camera_from_world * position;
        if p.z <= 0.0 {
            return None;
        }
        let uv = self.camera.camera.project(&p)?;
        let (w, h) = (self.camera.size.0 as f64, self.camera.size.1 as f64);
        if uv.x < 0.0 || uv.y < 0.0 || uv.x >= w || uv.y >= h {
            return None;
        }
        // The level the point should appear at, from its distance (ORB-SLAM2's PredictScale
        // needs the point's distance range; the nearest observation's level stands in for it).
        let radius_base = self.config.fuse_radius;
        let ur = uv.x - self.camera.bf / p.z;
        let mut best: Option<(u32, usize)> = None;
        let max_radius = radius_base * self.camera.scales.last().copied().unwrap_or(1.0);
        for i in grid.near(&kf.features, uv.x as f32, uv.y as f32, max_radius) {
            let f = &kf.features[i];
            let scale = self.camera.scales.get(f.octave as usize).copied().unwrap_or(1.0);
            let radius = f64::from(radius_base * scale);
            let (ex, ey) = (uv.x - f64::from(f.x), uv.y - f64::from(f.y));
            let information = 1.0 / f64::from(scale * scale);
            let chi2 = match f.stereo {
                Some((u_right, _)) => {
                    let er = ur - f64::from(u_right);
                    (ex * ex + ey * ey + er * er) * information
                }
                None => (ex * ex + ey * ey) * information,
            };
            let limit = if f.stereo.is_some() {
                bundle_adjust::pose::CHI2_STEREO
            } else {
                bundle_adjust::pose::CHI2_MONO
            };
            if ex.abs() > radius || ey.abs() > radius || chi2 > limit {
                continue;
            }
            let d = hamming(descriptor, &kf.descriptors[i]);
            if d <= TH_LOW && best.is_none_or(|(bd, _)| d < bd) {
                best = Some((d, i));
            }
        }
        best.map(|(_, i)| (i, kf.point(i)))
    }

    /// New points from the keyframe's stereo keypoints that have none: each is placed at its stereo
    /// depth, searched in the neighbours, and created when a neighbour's free keypoint matches it.
    fn create_points(
        &self,
        map: &mut Map,
        keyframe: KeyFrameId,
        neighbours: &[KeyFrameId],
        grids: &mut BTreeMap<KeyFrameId, Grid>,
    ) -> usize {
        for &k in neighbours {
            self.grid(grids, map, k);
        }
        let grids: Vec<(KeyFrameId, &Grid)> =
            neighbours.iter().filter_map(|&k| grids.get(&k).map(|g| (k, g))).collect();
        let Some(kf) = map.keyframe(keyframe) else { return 0 };
        let world_from_camera = kf.camera_from_world.inverse();
        let candidates: Vec<(usize, Point3<f64>, [u8; 32])> = kf
            .features
            .iter()
            .enumerate()
            .filter(|(i, _)| kf.point(*i).is_none())
            .filter_map(|(i, f)| {
                let (_, depth) = f.stereo?;
                let p = self.camera.camera.unproject(f64::from(f.x), f64::from(f.y), f64::from(depth));
                Some((i, world_from_camera * p, kf.descriptors[i]))
            })
            .collect();
        let mut created = 0;
        for (i, position, descriptor) in candidates {
            let matches: Vec<(KeyFrameId, usize)> = grids
                .iter()
                .filter_map(|&(k, grid)| {
                    let (j, existing) = self.find_in(map, grid, k, &position, &descriptor)?;
                    existing.is_none().then_some((k, j))
                })
                .collect();
            if matches.is_empty() {
                continue;
            }
            let Ok(point) = map.add_point(position, descriptor, keyframe) else { continue };
            let _ = map.add_observation(point, keyframe, i);
            for (k, j) in matches {
                let _ = map.add_observation(point, k, j);
            }
            created += 1;
        }
        created
    }

    /// The window-search grid of keyframe `k`, built on first use.
    fn grid<'g>(
        &self,
        grids: &'g mut BTreeMap<KeyFrameId, Grid>,
        map: &Map,
        k: KeyFrameId,
    ) -> Option<&'g Grid> {
        let features = &map.keyframe(k)?.features;
        Some(grids.entry(k).or_insert_with(|| Grid::new(features, self.camera.size)))
    }

    /// ORB-SLAM2's `SearchInNeighbors`: the keyframe's points are searched in its neighbours (and
    /// theirs), and the neighbours' points in the keyframe; a match on a keypoint without a point
    /// adds an observation, a match on one with another point merges the two (the more observed
    /// one stays).
    fn fuse(
        &self,
        map: &mut Map,
        keyframe: KeyFrameId,
        neighbours: &[KeyFrameId],
        grids: &mut BTreeMap<KeyFrameId, Grid>,
    ) -> usize {
        let mut targets: BTreeSet<KeyFrameId> = BTreeSet::new();
        for &k in neighbours {
            targets.insert(k);
            for k2 in map.covisible(k, self.config.second_neighbours) {
                if k2 != keyframe {
                    targets.insert(k2);
                }
            }
        }
        let mut fused = 0;
        // Keyframe → targets.
        for &target in &targets {
            let Some(grid) = self.grid(grids, map, target) else { continue };
            let points: Vec<MapPointId> =
                map.keyframe(keyframe).map(|k| k.points().map(|(_, p)| p).collect()).unwrap_or_default();
            fused += self.fuse_into(map, grid, target, &points);
        }
        // Targets → keyframe.
        let mut theirs: BTreeSet<MapPointId> = BTreeSet::new();
        for &target in &targets {
            if let Some(t) = map.keyframe(target) {
                theirs.extend(t.points().map(|(_, p)| p));
            }
        }
        if let Some(grid) = self.grid(grids, map, keyframe) {
            let points: Vec<MapPointId> = theirs.into_iter().collect();
            fused += self.fuse_into(map, grid, keyframe, &points);
        }
        let _ = map.update_connections(keyframe);
        for target in targets {
            let _ = map.update_connections(target);
        }
        fused
    }

    fn fuse_into(&self, map: &mut Map, grid: &Grid, target: KeyFrameId, points: &[MapPointId]) -> usize {
        let mut fused = 0;
        for &p in points {
            let Some(mp) = map.point(p) else { continue };
            if mp.observations().contains_key(&target) {
                continue;
            }
            let (position, descriptor) = (mp.position, mp.descriptor);
            let Some((i, existing)) = self.find_in(map, grid, target, &position, &descriptor) else {
                continue;
            };
            match existing {
                None => {
                    if map.add_observation(p, target, i).is_ok() {
                        fused += 1;
                    }
                }
                Some(q) if q != p => {
                    let (keep, drop) = if map.weighted_observations(q) >= map.weighted_observations(p) {
                        (q, p)
                    } else {
                        (p, q)
                    };
                    if map.replace_point(drop, keep).is_ok() {
                        fused += 1;
                    }
                }
                Some(_) => {}
            }
        }
        fused
    }

    /// ORB-SLAM2's `LocalBundleAdjustment` on a map it may write at once. Returns free
    /// keyframes, points and dropped observations.
    fn local_ba(&self, map: &mut Map, keyframe: KeyFrameId) -> (usize, usize, usize) {
        let Some(mut window) = Window::local(map, keyframe, &self.camera.scales) else { return (0, 0, 0) };
        let inliers = self.optimize(&mut window);
        Self::apply(map, &window, &inliers)
    }

    /// Local BA's schedule on a window (needs no map); returns which observations are inliers.
    fn optimize(&self, window: &mut Window) -> Vec<bool> {
        let observations = window.observations.iter();
        let mut problem = Problem::new(
            window.poses.clone(),
            window.fixed.clone(),
            window.positions.clone(),
            observations
                .map(|o| BaObservation::new(o.pose, o.point, o.uv, o.u_right, o.information))
                .collect(),
        );
        let abort = || self.abort.as_ref().is_some_and(|f| f.load(Ordering::Relaxed));
        let (camera, bf) = (&self.camera.camera, self.camera.bf);
        let inliers = solve_rejecting_outliers(&mut problem, camera, bf, self.config.ba_iterations, &abort);
        window.poses = problem.poses;
        window.positions = problem.points;
        inliers
    }

    /// Writes a window back; returns its free keyframes, points and dropped observations.
    fn apply(map: &mut Map, window: &Window, inliers: &[bool]) -> (usize, usize, usize) {
        let applied = window.apply(map, inliers);
        (applied.keyframes, window.points.len(), applied.outliers)
    }

    /// ORB-SLAM2's `KeyFrameCulling`: a neighbour whose close points are, for 90 % of them, seen
    /// by at least three other keyframes at the same or a finer level is erased.
    fn cull_keyframes(&self, map: &mut Map, keyframe: KeyFrameId) -> usize {
        let first = map.keyframe_ids().next();
        let mut culled = 0;
        for k in map.covisible(keyframe, usize::MAX) {
            if Some(k) == first {
                continue;
            }
            let Some(kf) = map.keyframe(k) else { continue };
            let (mut total, mut redundant) = (0usize, 0usize);
            for (i, p) in kf.points() {
                let f = &kf.features[i];
                if f.stereo.is_none_or(|(_, depth)| f64::from(depth) > self.camera.close_depth_m) {
                    continue;
                }
                total += 1;
                let Some(mp) = map.point(p) else { continue };
                if mp.observations().len() <= 3 {
                    continue;
                }
                let others = mp
                    .observations()
                    .iter()
                    .filter(|&(&other, &j)| {
                        other != k
                            && map
                                .keyframe(other)
                                .and_then(|o| o.features.get(j))
                                .is_some_and(|g| g.octave <= f.octave + 1)
                    })
                    .count();
                if others >= 3 {
                    redundant += 1;
                }
            }
            if total > 0
                && redundant as f64 > self.config.redundancy * total as f64
                && map.erase_keyframe(k).is_ok()
            {
                culled += 1;
            }
        }
        culled
    }
}
