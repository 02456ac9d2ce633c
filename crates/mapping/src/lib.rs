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
//! - Monocular keyframes (no depth) take ORB-SLAM2's way: keypoints without a point are matched
//!   with each neighbour's through the direct index and the epipolar constraint, and triangulated
//!   where the rays have parallax ([`MapperCamera::monocular`]).
//! - Local BA runs to completion in lock-step; beside a mapping thread, tracking's interrupt
//!   (a keyframe wanted while mapping is busy) ends it early, as ORB-SLAM2's `InterruptBA`.

use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::Instant;

use bundle_adjust::ba::{BaObservation, Problem, solve_rejecting_outliers};
use geometry::nalgebra::{Matrix3, Matrix4, Point3, Vector3};
use geometry::{Pinhole, Se3};
use map::{
    Feature, KeyFrame, KeyFrameGrid, KeyFrameId, Map, MapEdit, MapPointId, PointViewing, SharedMap, Window,
    hamming,
};

/// Descriptor distance for accepting a match (ORB-SLAM2's `TH_LOW`).
pub const TH_LOW: u32 = 50;

/// Points searched between two [`MapEdit::pause`]s of a shared map's lock (about a millisecond
/// of work): tracking, waiting for the map, waits that long and not for the whole keyframe.
const PAUSE_EVERY: usize = 128;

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
    /// No depth (a monocular camera): new points are triangulated between keyframes, and
    /// ORB-SLAM2's monocular thresholds apply — [`MappingConfig::monocular_neighbours`]
    /// neighbours, a recent point culled when two keyframes later it has at most two
    /// observations, keyframe redundancy judged over all of a keyframe's points.
    pub monocular: bool,
}

/// Thresholds (ORB-SLAM2's stereo values by default).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MappingConfig {
    /// Neighbours searched for new points and fused with (ORB-SLAM2 stereo: 10).
    pub neighbours: usize,
    /// The same for a monocular camera (ORB-SLAM2: 20).
    pub monocular_neighbours: usize,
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
    /// Threads of local BA (the mapping thread's own among them); the result does not depend
    /// on it. Default: as many as the process may use.
    pub ba_threads: usize,
}

impl Default for MappingConfig {
    fn default() -> Self {
        Self {
            neighbours: 10,
            monocular_neighbours: 20,
            second_neighbours: 5,
            fuse_radius: 3.0,
            ba_iterations: (5, 10),
            redundancy: 0.9,
            local_ba: true,
            ba_threads: std::thread::available_parallelism().map_or(1, |n| n.get()),
        }
    }
}

/// What processing one keyframe did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MappingReport {
    /// Recent points erased by culling.
    pub culled_points: usize,
    /// Points created from stereo keypoints matched in neighbours, or triangulated.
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
    /// Fusion, local BA and keyframe culling were left out because more keyframes were waiting
    /// (ORB-SLAM2's `CheckNewKeyFrames`; see [`LocalMapper::with_queue`]).
    pub hurried: bool,
}

/// Local mapping state carried from keyframe to keyframe.
pub struct LocalMapper {
    camera: MapperCamera,
    config: MappingConfig,
    /// When one is raised, a local BA in progress ends at its next iteration.
    aborts: Vec<Arc<AtomicBool>>,
    /// Keyframes waiting behind the one being mapped, when mapping runs on its own thread.
    queue: Option<Arc<AtomicUsize>>,
    /// Points created in the last keyframes, still on probation.
    recent: VecDeque<MapPointId>,
}

impl LocalMapper {
    /// A mapper for `camera`.
    pub fn new(camera: MapperCamera, config: MappingConfig) -> Self {
        Self { camera, config, aborts: Vec::new(), queue: None, recent: VecDeque::new() }
    }

    /// The same mapper, its local BAs cut short at the next iteration (keeping the last accepted
    /// step) whenever `flag` is up: ORB-SLAM2's BA abort. Flags add up — a run's stop flag,
    /// tracking's interrupt (`tracking::mapping_status::MappingStatus::interrupt_flag`).
    pub fn with_abort(mut self, flag: Arc<AtomicBool>) -> Self {
        self.aborts.push(flag);
        self
    }

    /// The same mapper, hurrying while `waiting` (keyframes queued behind the one being mapped)
    /// is above 0, as ORB-SLAM2's mapping thread does: it still culls recent points and creates
    /// new ones, but leaves out fusion with the neighbours, local BA and keyframe culling, so
    /// that it catches up with tracking (`tracking::mapping_status::MappingStatus::waiting_counter`).
    pub fn with_queue(mut self, waiting: Arc<AtomicUsize>) -> Self {
        self.queue = Some(waiting);
        self
    }

    /// Whether keyframes wait behind the one being mapped.
    fn behind(&self) -> bool {
        self.queue.as_ref().is_some_and(|w| w.load(Ordering::SeqCst) > 0)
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
        if report.hurried {
            report.total_ms = start.elapsed().as_secs_f64() * 1e3;
            return report;
        }
        if self.config.local_ba && map.keyframes_in_map_of(keyframe) > 2 {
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
            if report.hurried {
                report.total_ms = start.elapsed().as_secs_f64() * 1e3;
                return report;
            }
            if self.config.local_ba && m.keyframes_in_map_of(keyframe) > 2 {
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

    /// The map edits before local BA: connections, point culling, new points, fusion — the last
    /// left out, and `report.hurried` set, while keyframes wait behind this one (checked before
    /// fusion and again after it, as ORB-SLAM2 does).
    fn prepare(&mut self, edit: &mut impl MapEdit, keyframe: KeyFrameId, report: &mut MappingReport) {
        let map = edit.map();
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
        report.created_points = if self.camera.monocular {
            let created = self.triangulate_points(edit, keyframe, &neighbours);
            let count = created.len();
            self.recent.extend(created);
            count
        } else {
            self.create_points(edit, keyframe, &neighbours, &mut grids)
        };
        if self.behind() {
            report.hurried = true;
            return;
        }
        report.fused = self.fuse(edit, keyframe, &neighbours, &mut grids);
        edit.pause();
        let map = edit.map();
        // As ORB-SLAM2 after fusing: the keyframe's points take their most central descriptor.
        let points: Vec<MapPointId> =
            map.keyframe(keyframe).map(|k| k.points().map(|(_, p)| p).collect()).unwrap_or_default();
        for p in points {
            let _ = map.update_descriptor(p);
        }
        // ORB-SLAM2 looks at its queue again before the local BA.
        report.hurried = self.behind();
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
            let min_observations = if self.camera.monocular { 2 } else { 3 };
            if found_ratio < 0.25 || (age >= 2 && map.weighted_observations(p) <= min_observations) {
                let _ = map.erase_point(p);
                culled += 1;
            } else if age < 3 {
                kept.push_back(p);
            }
        }
        self.recent = kept;
        culled
    }

    /// The neighbours to search: the best covisible keyframes, or the latest ones of the same map
    /// of the atlas while the covisibility graph is still thin.
    fn neighbours(&self, map: &Map, keyframe: KeyFrameId) -> Vec<KeyFrameId> {
        let n = if self.camera.monocular { self.config.monocular_neighbours } else { self.config.neighbours };
        let mut out = map.covisible(keyframe, n);
        if out.len() < n {
            // The newest keyframes before it, of its own map of the atlas only.
            let own = map.map_of(keyframe);
            let earlier: Vec<KeyFrameId> =
                map.keyframe_ids().filter(|&k| k < keyframe && map.map_of(k) == own).collect();
            for k in earlier.into_iter().rev() {
                if out.len() >= n {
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
        grid: &KeyFrameGrid,
        target: KeyFrameId,
        position: &Point3<f64>,
        descriptor: &[u8; 32],
        view: Option<&PointViewing>,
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
        // A map point is searched as ORB-SLAM2's `Fuse` does: within its scale-invariance
        // distances, under 60° from its mean viewing direction, at its predicted level or one
        // finer, in a window of that level's scale. A point still being made (a stereo keypoint's)
        // has no such range yet: any level, each candidate's own scale.
        let mut levels = 0..=self.camera.scales.len();
        if let Some(view) = view {
            let ray = position.coords - kf.camera_from_world.inverse().translation.vector;
            let distance = ray.norm();
            if distance < 0.8 * view.min_distance_m
                || distance > 1.2 * view.max_distance_m
                || ray.dot(&view.normal) < 0.5 * distance
            {
                return None;
            }
            let level = view.predicted_level(distance, &self.camera.scales);
            levels = level.saturating_sub(1)..=level;
        }
        let radius_base = self.config.fuse_radius;
        let ur = uv.x - self.camera.bf / p.z;
        let mut best: Option<(u32, usize)> = None;
        let max_radius = radius_base * self.camera.scales.last().copied().unwrap_or(1.0);
        for i in grid.near(&kf.features, uv.x as f32, uv.y as f32, max_radius) {
            let f = &kf.features[i];
            if !levels.contains(&(f.octave as usize)) {
                continue;
            }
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
        edit: &mut impl MapEdit,
        keyframe: KeyFrameId,
        neighbours: &[KeyFrameId],
        grids: &mut BTreeMap<KeyFrameId, KeyFrameGrid>,
    ) -> usize {
        let map = edit.map();
        for &k in neighbours {
            self.grid(grids, map, k);
        }
        let grids: Vec<(KeyFrameId, &KeyFrameGrid)> =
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
        for (n, (i, position, descriptor)) in candidates.into_iter().enumerate() {
            if n % PAUSE_EVERY == PAUSE_EVERY - 1 {
                edit.pause();
            }
            let map = edit.map();
            let matches: Vec<(KeyFrameId, usize)> = grids
                .iter()
                .filter_map(|&(k, grid)| {
                    let (j, existing) = self.find_in(map, grid, k, &position, &descriptor, None)?;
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

    /// ORB-SLAM2's `CreateNewMapPoints` for a monocular keyframe: with each neighbour whose
    /// baseline is at least 1 % of its median scene depth, the keypoints of both without a point
    /// are matched through the direct index ([`epipolar_matches`]) and triangulated where the
    /// rays differ by more than 1.15° (cosine < 0.9998); a point must lie in front of both
    /// cameras, reproject within χ² 5.991 at its level, and be seen at levels that fit the
    /// ratio of its distances (within 1.5 × the scale factor). Returns the new points.
    fn triangulate_points(
        &self,
        edit: &mut impl MapEdit,
        keyframe: KeyFrameId,
        neighbours: &[KeyFrameId],
    ) -> Vec<MapPointId> {
        let mut created = Vec::new();
        let scales = &self.camera.scales;
        let ratio_factor = 1.5 * f64::from(scales.get(1).copied().unwrap_or(1.2));
        for (n, &other) in neighbours.iter().enumerate() {
            if n > 0 {
                edit.pause();
            }
            let map = edit.map();
            let (Some(kf1), Some(kf2)) = (map.keyframe(keyframe), map.keyframe(other)) else { continue };
            let (pose1, pose2) = (kf1.camera_from_world, kf2.camera_from_world);
            let (centre1, centre2) = (pose1.inverse().translation.vector, pose2.inverse().translation.vector);
            let Some(median) = median_depth(map, other) else { continue };
            if (centre2 - centre1).norm() / median < 0.01 {
                continue;
            }
            let matches = epipolar_matches(&self.camera, kf1, kf2);
            let mut points = Vec::new();
            for (i, j) in matches {
                let (f1, f2) = (&kf1.features[i], &kf2.features[j]);
                let Some(x) = triangulate(&self.camera.camera, &pose1, f1, &pose2, f2) else { continue };
                let (s1, s2) = (f64::from(scales[f1.octave as usize]), f64::from(scales[f2.octave as usize]));
                let reprojects = |pose: &Se3, f: &Feature, s: f64| {
                    let p = pose * x;
                    p.z > 0.0
                        && self.camera.camera.project(&p).is_some_and(|uv| {
                            let (ex, ey) = (uv.x - f64::from(f.x), uv.y - f64::from(f.y));
                            ex * ex + ey * ey <= bundle_adjust::pose::CHI2_MONO * s * s
                        })
                };
                if !reprojects(&pose1, f1, s1) || !reprojects(&pose2, f2, s2) {
                    continue;
                }
                let (d1, d2) = ((x.coords - centre1).norm(), (x.coords - centre2).norm());
                if d1 == 0.0 || d2 == 0.0 {
                    continue;
                }
                let (ratio_dist, ratio_octave) = (d2 / d1, s1 / s2);
                if ratio_dist * ratio_factor < ratio_octave || ratio_dist > ratio_octave * ratio_factor {
                    continue;
                }
                points.push((i, j, x, kf1.descriptors[i]));
            }
            for (i, j, x, descriptor) in points {
                let Ok(point) = map.add_point(x, descriptor, keyframe) else { continue };
                let _ = map.add_observation(point, keyframe, i);
                let _ = map.add_observation(point, other, j);
                created.push(point);
            }
        }
        created
    }

    /// The window-search grid of keyframe `k`, built on first use.
    fn grid<'g>(
        &self,
        grids: &'g mut BTreeMap<KeyFrameId, KeyFrameGrid>,
        map: &Map,
        k: KeyFrameId,
    ) -> Option<&'g KeyFrameGrid> {
        let features = &map.keyframe(k)?.features;
        Some(grids.entry(k).or_insert_with(|| KeyFrameGrid::new(features)))
    }

    /// ORB-SLAM2's `SearchInNeighbors`: the keyframe's points are searched in its neighbours (and
    /// theirs), and the neighbours' points in the keyframe; a match on a keypoint without a point
    /// adds an observation, a match on one with another point merges the two (the more observed
    /// one stays).
    fn fuse(
        &self,
        edit: &mut impl MapEdit,
        keyframe: KeyFrameId,
        neighbours: &[KeyFrameId],
        grids: &mut BTreeMap<KeyFrameId, KeyFrameGrid>,
    ) -> usize {
        let map = edit.map();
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
            let map = edit.map();
            let Some(grid) = self.grid(grids, map, target) else { continue };
            let points: Vec<MapPointId> =
                map.keyframe(keyframe).map(|k| k.points().map(|(_, p)| p).collect()).unwrap_or_default();
            fused += self.fuse_into(edit, grid, target, &points);
        }
        // Targets → keyframe.
        let map = edit.map();
        let mut theirs: BTreeSet<MapPointId> = BTreeSet::new();
        for &target in &targets {
            if let Some(t) = map.keyframe(target) {
                theirs.extend(t.points().map(|(_, p)| p));
            }
        }
        if let Some(grid) = self.grid(grids, map, keyframe) {
            let points: Vec<MapPointId> = theirs.into_iter().collect();
            fused += self.fuse_into(edit, grid, keyframe, &points);
        }
        let map = edit.map();
        let _ = map.update_connections(keyframe);
        for target in targets {
            let _ = map.update_connections(target);
        }
        fused
    }

    fn fuse_into(
        &self,
        edit: &mut impl MapEdit,
        grid: &KeyFrameGrid,
        target: KeyFrameId,
        points: &[MapPointId],
    ) -> usize {
        let mut fused = 0;
        for (n, &p) in points.iter().enumerate() {
            if n % PAUSE_EVERY == PAUSE_EVERY - 1 {
                edit.pause();
            }
            let map = edit.map();
            let Some(mp) = map.point(p) else { continue };
            if mp.observations().contains_key(&target) {
                continue;
            }
            let (position, descriptor) = (mp.position, mp.descriptor);
            let view = map.viewing(p, &self.camera.scales);
            let Some((i, existing)) = self.find_in(map, grid, target, &position, &descriptor, view.as_ref())
            else {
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
        let abort = || self.aborts.iter().any(|f| f.load(Ordering::Relaxed));
        let (camera, bf) = (&self.camera.camera, self.camera.bf);
        let inliers = solve_rejecting_outliers(
            &mut problem,
            camera,
            bf,
            self.config.ba_iterations,
            self.config.ba_threads,
            &abort,
        );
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
                let far = f.stereo.is_none_or(|(_, depth)| f64::from(depth) > self.camera.close_depth_m);
                if far && !self.camera.monocular {
                    continue;
                }
                total += 1;
                let Some(mp) = map.point(p) else { continue };
                if mp.observations().len() <= 3 {
                    continue;
                }
                // Three other keyframes that see it at the same or a finer scale are enough
                // (ORB-SLAM2 stops counting there too).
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
                    .take(3)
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

/// The median depth of the points keyframe `k` observes, in its camera (ORB-SLAM2's
/// `ComputeSceneMedianDepth(2)`); `None` without points.
fn median_depth(map: &Map, k: KeyFrameId) -> Option<f64> {
    let kf = map.keyframe(k)?;
    let mut depths: Vec<f64> = kf
        .points()
        .filter_map(|(_, p)| map.point(p).map(|mp| (kf.camera_from_world * mp.position).z))
        .collect();
    depths.sort_by(f64::total_cmp);
    depths.get(depths.len().checked_sub(1)? / 2).copied()
}

/// ORB-SLAM2's `SearchForTriangulation`: pairs `(keypoint of kf1, keypoint of kf2)`, neither with
/// a point, under the same vocabulary node, the closest descriptor within `TH_LOW` whose keypoint
/// lies within χ²(1 dof, 95 %) = 3.84 of the epipolar line at its level and not near the
/// epipole; each keypoint of `kf2` is taken once. Needs the keyframes' direct indices (a
/// vocabulary).
fn epipolar_matches(camera: &MapperCamera, kf1: &KeyFrame, kf2: &KeyFrame) -> Vec<(usize, usize)> {
    let k = Matrix3::new(
        camera.camera.fx,
        0.0,
        camera.camera.cx,
        0.0,
        camera.camera.fy,
        camera.camera.cy,
        0.0,
        0.0,
        1.0,
    );
    let Some(k_inv) = k.try_inverse() else { return Vec::new() };
    // x1ᵀ F12 x2 = 0 for a point seen at x1 in kf1 and x2 in kf2.
    let one_from_two = kf1.camera_from_world * kf2.camera_from_world.inverse();
    let r12 = one_from_two.rotation.to_rotation_matrix().into_inner();
    let t12 = one_from_two.translation.vector;
    let fundamental = k_inv.transpose() * t12.cross_matrix() * r12 * k_inv;
    // kf1's centre seen from kf2.
    let epipole = camera
        .camera
        .project(&(kf2.camera_from_world * Point3::from(kf1.camera_from_world.inverse().translation.vector)));
    let scales = &camera.scales;
    let mut taken = vec![false; kf2.features.len()];
    let mut matches = Vec::new();
    for (in1, in2) in kf1.feature_vector().common(kf2.feature_vector()) {
        for &i in in1 {
            let i = i as usize;
            if kf1.point(i).is_some() {
                continue;
            }
            let f1 = &kf1.features[i];
            let (x1, y1) = (f64::from(f1.x), f64::from(f1.y));
            let a = x1 * fundamental[(0, 0)] + y1 * fundamental[(1, 0)] + fundamental[(2, 0)];
            let b = x1 * fundamental[(0, 1)] + y1 * fundamental[(1, 1)] + fundamental[(2, 1)];
            let c = x1 * fundamental[(0, 2)] + y1 * fundamental[(1, 2)] + fundamental[(2, 2)];
            let den = a * a + b * b;
            if den == 0.0 {
                continue;
            }
            let mut best: Option<(u32, usize)> = None;
            for &j in in2 {
                let j = j as usize;
                if taken[j] || kf2.point(j).is_some() {
                    continue;
                }
                let d = hamming(&kf1.descriptors[i], &kf2.descriptors[j]);
                if d > TH_LOW || best.is_some_and(|(bd, _)| d > bd) {
                    continue;
                }
                let f2 = &kf2.features[j];
                let s2 = f64::from(scales.get(f2.octave as usize).copied().unwrap_or(1.0));
                let (x2, y2) = (f64::from(f2.x), f64::from(f2.y));
                if let Some(e) = epipole
                    && (e.x - x2).powi(2) + (e.y - y2).powi(2) < 100.0 * s2
                {
                    continue;
                }
                let num = a * x2 + b * y2 + c;
                if num * num / den < 3.84 * s2 * s2 {
                    best = Some((d, j));
                }
            }
            if let Some((_, j)) = best {
                taken[j] = true;
                matches.push((i, j));
            }
        }
    }
    matches
}

/// Linear (DLT) triangulation of keypoints `f1` and `f2` seen from `pose1` and `pose2`
/// (`camera_from_world`), when their rays have parallax (cosine in (0, 0.9998)); world frame.
fn triangulate(
    camera: &Pinhole,
    pose1: &Se3,
    f1: &Feature,
    pose2: &Se3,
    f2: &Feature,
) -> Option<Point3<f64>> {
    let ray = |f: &Feature| {
        Vector3::new((f64::from(f.x) - camera.cx) / camera.fx, (f64::from(f.y) - camera.cy) / camera.fy, 1.0)
    };
    let (n1, n2) = (ray(f1), ray(f2));
    let (w1, w2) = (pose1.rotation.inverse() * n1, pose2.rotation.inverse() * n2);
    let cos = w1.dot(&w2) / (w1.norm() * w2.norm());
    if cos <= 0.0 || cos >= 0.9998 {
        return None;
    }
    let rows = |pose: &Se3| pose.to_homogeneous().fixed_view::<3, 4>(0, 0).into_owned();
    let (p1, p2) = (rows(pose1), rows(pose2));
    let mut a = Matrix4::zeros();
    a.set_row(0, &(p1.row(2) * n1.x - p1.row(0)));
    a.set_row(1, &(p1.row(2) * n1.y - p1.row(1)));
    a.set_row(2, &(p2.row(2) * n2.x - p2.row(0)));
    a.set_row(3, &(p2.row(2) * n2.y - p2.row(1)));
    let svd = a.svd(false, true);
    let v_t = svd.v_t?;
    let (k, _) = svd.singular_values.iter().enumerate().min_by(|a, b| a.1.total_cmp(b.1))?;
    let x = v_t.row(k);
    (x[3] != 0.0).then(|| Point3::new(x[0] / x[3], x[1] / x[3], x[2] / x[3]))
}
