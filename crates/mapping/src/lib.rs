//! Local mapping, after ORB-SLAM2's `LocalMapping`: each new keyframe is processed in turn —
//! recent map points culled (`culling`), new points created (`stereo_points` from stereo / RGB-D
//! depths, `triangulation` between monocular keyframes), duplicates fused with the neighbours'
//! (`fusion`), the covisible window bundle-adjusted with the keyframes that see its points held
//! fixed (`local_ba`), and redundant keyframes culled (`culling`).
//!
//! [`LocalMapper::process`] does all of it for one keyframe on a `&mut Map`.
//! [`LocalMapper::process_shared`] does it on a map shared with tracking, in two halves that a
//! caller may also call apart: [`LocalMapper::begin`] (the edits, then the local BA started on a
//! thread of its own on a copy of its window) and [`LocalMapper::complete`] (the BA written back,
//! keyframes culled), with tracking going on between the two.
//!
//! Differences from ORB-SLAM2:
//! - New stereo points: ORB-SLAM2 matches the new keyframe with each neighbour by bag-of-words
//!   and the epipolar constraint, then triangulates (or takes the stereo depth when the parallax
//!   is low). Here a stereo keypoint without a point is projected into each neighbour with its
//!   own depth and matched there by descriptor in a small window; the point keeps the stereo
//!   depth of the new keyframe and local BA refines it.
//! - Monocular keyframes (no depth) take ORB-SLAM2's way: keypoints without a point are matched
//!   with each neighbour's through the direct index and the epipolar constraint, and triangulated
//!   where the rays have parallax ([`MapperCamera::monocular`]).
//! - Local BA runs to completion when begun and completed apart ([`LocalMapper::begin`]); on a
//!   free mapping thread, tracking's interrupt (a keyframe wanted while mapping is busy) ends it
//!   early, as ORB-SLAM2's `InterruptBA`.

use std::collections::{BTreeMap, VecDeque};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::Instant;

use geometry::Pinhole;
use map::{KeyFrameId, Map, MapEdit, MapPointId, SharedMap, Window};

pub use local_ba::LocalBa;

/// Descriptor distance for accepting a match (ORB-SLAM2's `TH_LOW`).
pub const TH_LOW: u32 = 50;

/// Points searched between two [`MapEdit::pause`]s of a shared map's lock (about a millisecond
/// of work): tracking, waiting for the map, waits that long and not for the whole keyframe.
const PAUSE_EVERY: usize = 128;

mod culling;
mod fusion;
mod local_ba;
mod stereo_points;
mod triangulation;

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
    /// Time spent on the whole step, milliseconds: the edits, the local BA and the culling (for a
    /// keyframe mapped in two halves, not the time between them).
    pub total_ms: f64,
    /// Of which local BA, milliseconds.
    pub ba_ms: f64,
    /// Of neither, the time [`LocalMapper::complete`] waited for the local BA's thread,
    /// milliseconds.
    pub ba_wait_ms: f64,
    /// Fusion, local BA and keyframe culling were left out because more keyframes were waiting
    /// (ORB-SLAM2's `CheckNewKeyFrames`; see [`LocalMapper::with_queue`]).
    pub hurried: bool,
}

/// A keyframe whose mapping [`LocalMapper::begin`] began: the map edits before local BA are
/// made and its local BA ([`LocalBa`]) runs on a thread of its own until
/// [`LocalMapper::complete`] writes it back.
#[derive(Debug)]
pub struct MappingInFlight {
    keyframe: KeyFrameId,
    report: MappingReport,
    ba: Option<LocalBa>,
    /// Whether local BA and keyframe culling follow (not for a keyframe already gone, nor one
    /// mapped in a hurry).
    rest: bool,
}

impl MappingInFlight {
    /// Whether its local BA is done (then [`LocalMapper::complete`] does not wait for it).
    pub fn is_finished(&self) -> bool {
        self.ba.as_ref().is_none_or(LocalBa::is_finished)
    }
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

    /// Whether the keyframe being mapped is to be mapped in a hurry: asked for (`hurry`), or
    /// keyframes wait behind it.
    fn behind(&self, hurry: bool) -> bool {
        hurry || self.queue.as_ref().is_some_and(|w| w.load(Ordering::SeqCst) > 0)
    }

    /// Processes a new keyframe; the map must already hold it with its tracked observations and
    /// the points tracking created for it.
    pub fn process(&mut self, map: &mut Map, keyframe: KeyFrameId) -> MappingReport {
        let start = Instant::now();
        let mut report = MappingReport::default();
        if map.keyframe(keyframe).is_none() {
            return report;
        }
        self.prepare(map, keyframe, &mut report, false);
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

    /// [`LocalMapper::process`] on a map shared with a tracking thread: [`LocalMapper::begin`]
    /// and, once its local BA is done, [`LocalMapper::complete`]. The write lock is held for the
    /// map edits, not for the bundle adjustment, which works on a copy of its window.
    pub fn process_shared(&mut self, map: &SharedMap, keyframe: KeyFrameId) -> MappingReport {
        let in_flight = self.begin(map, keyframe, false);
        self.complete(map, in_flight)
    }

    /// The first half of [`LocalMapper::process_shared`]: the map edits before local BA
    /// (connections, point culling, new points, fusion), then the local BA started on a thread
    /// of its own on a copy of the keyframe's window. The map is free again on return; whatever
    /// the caller does to it before [`LocalMapper::complete`] is kept (the BA's result is
    /// written over it, as when tracking edits the map during a local BA of ORB-SLAM2's).
    /// With `hurry`, the keyframe is mapped as when keyframes queue behind it
    /// ([`LocalMapper::with_queue`]): new points only, no fusion, no local BA, no culling.
    pub fn begin(&mut self, map: &SharedMap, keyframe: KeyFrameId, hurry: bool) -> MappingInFlight {
        let start = Instant::now();
        let mut in_flight =
            MappingInFlight { keyframe, report: MappingReport::default(), ba: None, rest: false };
        let mut m = map.write();
        if m.keyframe(keyframe).is_none() {
            return in_flight;
        }
        self.prepare(&mut m, keyframe, &mut in_flight.report, hurry);
        in_flight.rest = !in_flight.report.hurried;
        if in_flight.rest && self.config.local_ba && m.keyframes_in_map_of(keyframe) > 2 {
            in_flight.ba =
                Window::local(&m, keyframe, &self.camera.scales).map(|w| LocalBa::start(self.solver(), w));
        }
        in_flight.report.total_ms = start.elapsed().as_secs_f64() * 1e3;
        in_flight
    }

    /// The second half of [`LocalMapper::process_shared`]: waits for the local BA that
    /// [`LocalMapper::begin`] started, writes it back and culls redundant keyframes. Returns what
    /// the whole keyframe's mapping did; its times are the work done (the edits, the BA, the
    /// culling), not the time the BA waited to be written back.
    pub fn complete(&mut self, map: &SharedMap, in_flight: MappingInFlight) -> MappingReport {
        let MappingInFlight { keyframe, mut report, ba, rest } = in_flight;
        if !rest {
            return report;
        }
        let waiting = Instant::now();
        let optimized = ba.and_then(LocalBa::join);
        report.ba_wait_ms = waiting.elapsed().as_secs_f64() * 1e3;
        let start = Instant::now();
        let mut m = map.write();
        let mut optimize_ms = 0.0;
        if let Some((window, inliers, ms)) = optimized {
            (report.ba_keyframes, report.ba_points, report.ba_outliers) =
                Self::apply(&mut m, &window, &inliers);
            optimize_ms = ms;
            report.ba_ms = ms + start.elapsed().as_secs_f64() * 1e3;
        }
        report.culled_keyframes = self.cull_keyframes(&mut m, keyframe);
        report.total_ms += optimize_ms + start.elapsed().as_secs_f64() * 1e3;
        report
    }

    /// The map edits before local BA: connections, point culling, new points, fusion — the last
    /// left out, and `report.hurried` set, with `hurry` or while keyframes wait behind this one
    /// (checked before fusion and again after it, as ORB-SLAM2 does).
    fn prepare(
        &mut self,
        edit: &mut impl MapEdit,
        keyframe: KeyFrameId,
        report: &mut MappingReport,
        hurry: bool,
    ) {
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
        if self.behind(hurry) {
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
        report.hurried = self.behind(hurry);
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
}

/// The README's example, compiled and run as a doctest.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;
