//! The running system: frames from a [`Sequence`] go through ORB extraction (left and right on
//! two threads), tracking and local mapping; with pipelining, frame N+1 is extracted on its own
//! thread while frame N is tracked and mapped. What follows each keyframe — local mapping, loop
//! detection and correction, the global BA a correction starts (on a thread of its own) — runs
//! at points fixed by the frame sequence, its local BA beside the tracking of the next frames
//! ([`MappingSchedule::Lagged`], deterministic), or on ORB-SLAM2's free mapping thread
//! ([`MappingSchedule::Free`]). In real-time mode
//! frames arrive at the camera rate and a frame that arrives while the system is still busy is
//! dropped when a newer one is there (the newest frame wins).

use std::collections::BTreeSet;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use dataset_io::{Calibration, DatasetFormat, Sequence, Settings};
use geometry::{CalibratedCamera, Pinhole, RadTan, Se3, StereoRectification, StereoRig, Trajectory};
use loop_closing::{DetectedLoop, GlobalBaReport, LoopCorrection, RefusedLoop, SeamCrossing, Vocabulary};
use map::{KeyFrameId, Map, MapIndex, MapPointId, SharedMap};
use mapping::{MapperCamera, MappingConfig, MappingReport};
use orb_features::{ExtractError, OrbParams};
use tracking::frame::CameraSetup;
use tracking::tracker::{TrackerConfig, TrackingState};
use vx_graph::Profiler;

pub use crate::keyframes::{GLOBAL_BA_JOIN_KEYFRAMES, KeyframeReport};

mod camera;
mod lagged;
mod run;

use run::run;

/// Which sensor the run uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// Rectified stereo pairs.
    Stereo,
    /// A gray image and a registered depth image.
    Rgbd,
    /// The left (or only) image: the map starts from two views and has no metric scale (ATE is
    /// then taken after a Sim(3) alignment). Needs a vocabulary: new points are triangulated
    /// between keyframes matched through its direct index, as in ORB-SLAM2.
    Monocular,
}

/// Where ORB extraction runs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Backend {
    /// On CPU threads (the left and right images in parallel).
    #[default]
    Cpu,
    /// On the GPU (`gpu-kernels`), both images of a pair in one submission; the output equals
    /// the CPU's, so the trajectory does too. Without a usable GPU, or when it fails mid-run, the
    /// system says so and goes on with the CPU from that frame.
    Gpu,
}

/// The lag of [`MappingSchedule::Lagged`] that ran fastest on two cores among those measured
/// (docs/CONCURRENCY.md). Not the default: with it a stereo run of the fault suite placed frames
/// 4.7 m off after two white frames, which lock-step does not.
pub const FAST_MAPPING_LAG: usize = 8;

/// When a keyframe's local mapping and loop closing run, relative to tracking.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MappingSchedule {
    /// At points fixed by the frame sequence, so that the trajectory is the same to the last
    /// bit on every run, whatever the thread timing, the core count or the extraction backend.
    /// The keyframe a frame makes is mapped in two halves on tracking's thread. Right after
    /// that frame: local mapping's edits (point culling, new points, fusion), then its local BA
    /// started on a thread of its own on a copy of its window. The BA runs while the next `lag`
    /// tracked frames are tracked against the map without it; before the one after them (or
    /// before the next keyframe's first half, if that comes sooner) it is written back,
    /// keyframes are culled, and loops are detected and corrected. Tracking waits there only
    /// when the BA is not done yet. While a keyframe is in flight, tracking decides keyframes
    /// as in lock-step (never held back: one made while a BA is in flight is mapped in a hurry,
    /// new points only, as ORB-SLAM2's mapping does when keyframes queue); a running local BA is
    /// never cut short.
    ///
    /// `Lagged(0)` is lock-step: every keyframe is wholly mapped before the next frame. A
    /// monocular run maps in lock-step whatever the lag: its new points come from local mapping
    /// alone, and with lagged BAs its maps broke (a blackout's new map never merged, ATE 19 m;
    /// docs/CONCURRENCY.md).
    Lagged(usize),
    /// ORB-SLAM2's layout: local mapping and loop closing on a thread of their own, taking each
    /// keyframe as soon as they can, tracking holding keyframes back while mapping is busy and
    /// cutting its local BA short, the global BA written back as soon as it is done. Faster
    /// where mapping lags far behind, but the trajectory depends on thread timing.
    Free,
}

/// Lock-step, `Lagged(0)`.
impl Default for MappingSchedule {
    fn default() -> Self {
        Self::Lagged(0)
    }
}

/// How the system runs.
#[derive(Clone, Debug)]
pub struct SystemConfig {
    /// Sensor.
    pub mode: Mode,
    /// Where ORB extraction runs.
    pub backend: Backend,
    /// Tracker thresholds.
    pub tracker: TrackerConfig,
    /// Local mapping thresholds; `None` runs tracking alone (visual odometry against its own
    /// keyframes, to measure what local mapping brings).
    pub mapping: Option<MappingConfig>,
    /// Extract frame N+1 while frame N is tracked.
    pub pipeline: bool,
    /// Feed frames at this rate (Hz) and drop the ones that arrive while the system is busy;
    /// `None` processes every frame as fast as possible.
    pub realtime_rate_hz: Option<f64>,
    /// Process only these frames (positions in the sequence) as fast as possible, the others
    /// reported dropped: the frames a paced run kept (its `frames.csv`), so that the run is
    /// replayed exactly. Not with `realtime_rate_hz`.
    pub kept_frames: Option<Arc<BTreeSet<usize>>>,
    /// Process only the first this many frames of the sequence.
    pub max_frames: Option<usize>,
    /// When each keyframe's local mapping and loop closing run, relative to tracking.
    pub mapping_schedule: MappingSchedule,
    /// The bag-of-words vocabulary for reference-keyframe tracking, keyframe indexing and
    /// relocalization ([`crate::vocabulary`]); `None` tracks without (no relocalization).
    pub vocabulary: Option<Arc<Vocabulary>>,
    /// Correct the map when a loop is detected (detection needs a vocabulary); `false` only
    /// reports the loops.
    pub loop_correction: bool,
    /// Accept a loop only when the new keyframe's best covisible keyframes confirm it
    /// ([`loop_closing::LoopConfig::neighbours_to_confirm`]); `false` accepts it on the new
    /// keyframe alone, as ORB-SLAM2 does. Refused candidates are in
    /// [`KeyframeReport::refused_loops`].
    pub confirm_loops: bool,
    /// After each loop correction, bundle-adjust the whole map on its own thread, as ORB-SLAM2
    /// does (see [`KeyframeReport::global_ba`]).
    pub global_ba: bool,
    /// Start from this map (a loaded map file, [`crate::map_file::load_map`]) instead of an
    /// empty one: the first frames are relocalized in it. With
    /// [`TrackerConfig::localization_only`] the run only localizes in it (no local mapping, no
    /// loop closing: ORB-SLAM2's localization mode).
    pub initial_map: Option<Arc<Map>>,
    /// When this flag goes up (a signal handler's, say), the run stops at the next frame: no
    /// more frames are read, keyframes still queued for the mapping thread are left unmapped, a
    /// running global BA is abandoned, and the report covers the frames processed so far.
    pub stop: Option<Arc<AtomicBool>>,
    /// Where the run records its timeline: every node of the extraction graph for every frame,
    /// plus `tracking` and `keyframes` tracks (open its [`Profiler::to_chrome_trace`] in
    /// ui.perfetto.dev). `None` records nothing.
    pub profiler: Option<Arc<Profiler>>,
}

/// Stereo, CPU extraction, ORB-SLAM2's tracking and local mapping thresholds in lock-step, every
/// frame as fast as possible; loop correction with confirmation and the global BA once a
/// vocabulary is set (none is); no map to start from, no stop flag, no profiler.
impl Default for SystemConfig {
    fn default() -> Self {
        Self {
            mode: Mode::Stereo,
            backend: Backend::Cpu,
            tracker: TrackerConfig::default(),
            mapping: Some(MappingConfig::default()),
            pipeline: false,
            realtime_rate_hz: None,
            kept_frames: None,
            max_frames: None,
            mapping_schedule: MappingSchedule::default(),
            vocabulary: None,
            loop_correction: true,
            confirm_loops: true,
            global_ba: true,
            initial_map: None,
            stop: None,
            profiler: None,
        }
    }
}

impl SystemConfig {
    /// Checks what a run checks before it starts: localization needs a map, a map needs the
    /// vocabulary its keyframes were indexed with, monocular mode needs a vocabulary, a replay of
    /// kept frames is not paced.
    pub fn validate(&self) -> Result<(), SystemError> {
        if self.tracker.localization_only && self.initial_map.is_none() {
            return Err(SystemError::Config(
                "localization only needs a map to localize in (a map file)".into(),
            ));
        }
        if self.initial_map.is_some() && self.vocabulary.is_none() {
            return Err(SystemError::Config(
                "starting from a map needs the vocabulary its keyframes were indexed with".into(),
            ));
        }
        if self.mode == Mode::Monocular && self.vocabulary.is_none() {
            return Err(SystemError::Config(
                "monocular mode needs a vocabulary: new points are matched between keyframes through its \
                 direct index (use --vocabulary builtin or a file)"
                    .into(),
            ));
        }
        if self.realtime_rate_hz.is_some() && self.kept_frames.is_some() {
            return Err(SystemError::Config(
                "the frames of a replay were kept by an earlier paced run: a replay is not paced again"
                    .into(),
            ));
        }
        Ok(())
    }
}

/// Why a run could not start or stopped.
#[derive(Debug, thiserror::Error)]
pub enum SystemError {
    /// Reading the dataset failed.
    #[error(transparent)]
    Dataset(#[from] dataset_io::Error),
    /// A vocabulary could not be read or trained.
    #[error(transparent)]
    Vocabulary(#[from] loop_closing::VocabularyError),
    /// The extractor refused its parameters or an image.
    #[error(transparent)]
    Extract(#[from] ExtractError),
    /// The extraction graph could not be built or failed on a frame.
    #[error("extraction graph: {0}")]
    Graph(#[from] vx_graph::GraphError),
    /// The configuration does not fit the dataset.
    #[error("{0}")]
    Config(String),
    /// A worker thread panicked.
    #[error("the {0} thread stopped unexpectedly")]
    Thread(&'static str),
}

/// The camera, ORB parameters and depth scale of a sequence, from its own calibration and an
/// optional ORB-SLAM2 settings file (which wins where both speak).
#[derive(Clone, Debug, PartialEq)]
pub struct SequenceSetup {
    /// Camera, close-depth threshold and image size (of the rectified images, when rectified).
    pub camera: CameraSetup,
    /// Extractor parameters (ORB-SLAM2's values for the dataset's kind unless the settings say
    /// otherwise: 2000 features for KITTI, 1200 for EuRoC, 1000 for TUM).
    pub orb: OrbParams,
    /// Depth image units per metre (TUM: 5000), for RGB-D.
    pub depth_per_metre: Option<f64>,
    /// Maps that rectify an unrectified stereo pair (EuRoC) before extraction; poses are reported
    /// for the raw left camera all the same.
    pub rectification: Option<Arc<StereoRectification>>,
}

/// ORB-SLAM2's `ThDepth` for KITTI: points closer than 35 baselines are "close".
pub const DEFAULT_TH_DEPTH: f64 = 35.0;

impl SequenceSetup {
    /// Works out the setup of `sequence` for `mode`.
    pub fn new(sequence: &Sequence, settings: Option<&Settings>, mode: Mode) -> Result<Self, SystemError> {
        let (width, height) = sequence.image_size();
        let from_settings = settings.map(|s| {
            let c = &s.camera;
            (Pinhole { fx: c.fx, fy: c.fy, cx: c.cx, cy: c.cy }, s.bf.map(|bf| bf / c.fx))
        });
        let mut rectification = None;
        let (camera, baseline_m) = match (sequence.calibration(), from_settings) {
            (Calibration::Euroc(euroc), _) => {
                let Some(right) = &euroc.right else {
                    return Err(SystemError::Config(format!(
                        "{}: the EuRoC recording has no cam1, stereo needs it",
                        sequence.root().display()
                    )));
                };
                let calibrated = |c: &dataset_io::EurocCamera| {
                    let [fx, fy, cx, cy] = c.intrinsics;
                    let [k1, k2, p1, p2] = c.distortion;
                    CalibratedCamera {
                        pinhole: Pinhole { fx, fy, cx, cy },
                        distortion: RadTan { k1, k2, p1, p2 },
                    }
                };
                let right_from_left = right.body_from_camera.inverse() * euroc.left.body_from_camera;
                let r = StereoRectification::new(
                    &calibrated(&euroc.left),
                    &calibrated(right),
                    &right_from_left,
                    (width as usize, height as usize),
                );
                let rig = r.rig;
                rectification = Some(Arc::new(r));
                (rig.camera, rig.baseline_m)
            }
            (_, Some((camera, Some(baseline)))) => (camera, baseline),
            (Calibration::Kitti(k), _) => {
                let (fx, fy, cx, cy) = k.intrinsics();
                (Pinhole { fx, fy, cx, cy }, k.baseline_m())
            }
            (_, Some((camera, None))) if mode == Mode::Monocular => (camera, 0.0),
            (_, Some((_, None))) => {
                return Err(SystemError::Config(format!(
                    "the settings file has no Camera.bf, needed for {mode:?} with a {:?} dataset",
                    sequence.format()
                )));
            }
            (_, None) => {
                return Err(SystemError::Config(format!(
                    "a {:?} dataset needs --settings with the camera (Camera.fx/fy/cx/cy, Camera.bf)",
                    sequence.format()
                )));
            }
        };
        if mode == Mode::Stereo && sequence.frames().iter().all(|f| f.right.is_none()) {
            return Err(SystemError::Config(format!(
                "{}: the dataset has no right images, stereo mode needs them",
                sequence.root().display()
            )));
        }
        let depth_per_metre = settings.and_then(|s| s.depth_map_factor);
        if mode == Mode::Rgbd && depth_per_metre.is_none() {
            return Err(SystemError::Config("RGB-D mode needs DepthMapFactor in the settings file".into()));
        }
        let th_depth = settings.and_then(|s| s.th_depth).unwrap_or(DEFAULT_TH_DEPTH);
        let default_features = match sequence.format() {
            DatasetFormat::Kitti => 2000,
            DatasetFormat::Euroc => 1200,
            DatasetFormat::Tum => 1000,
        };
        let orb = settings.map_or_else(
            || OrbParams { n_features: default_features, ..OrbParams::default() },
            |s| OrbParams {
                n_features: s.orb.n_features,
                scale_factor: s.orb.scale_factor as f32,
                n_levels: s.orb.n_levels,
                ini_th_fast: s.orb.ini_th_fast,
                min_th_fast: s.orb.min_th_fast,
            },
        );
        Ok(Self {
            camera: CameraSetup {
                rig: StereoRig { camera, baseline_m },
                close_depth_m: th_depth * baseline_m,
                size: (width as usize, height as usize),
            },
            orb,
            depth_per_metre,
            rectification,
        })
    }
}

/// What happened to one input frame.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameReport {
    /// Sequence index.
    pub index: usize,
    /// Capture time, seconds.
    pub timestamp_s: f64,
    /// Never processed: dropped in real-time mode, or unusable (its warning says why).
    pub dropped: bool,
    /// Tracking state after it (`NotInitialized` for a dropped frame before the map exists).
    pub state: TrackingState,
    /// Its pose, `camera_from_world` (world = the first keyframe's camera): where tracking put
    /// it in the per-frame callback; in the [`RunReport`], the final estimate, recomposed from its
    /// reference keyframe's final pose as ORB-SLAM2 writes trajectories.
    pub camera_from_world: Option<Se3>,
    /// Map points it tracked.
    pub tracked_points: usize,
    /// Whether it became a keyframe.
    pub new_keyframe: bool,
    /// ORB extraction of both images and stereo matching (or the depth lookup), milliseconds.
    pub extract_ms: f64,
    /// Tracking, milliseconds (its wait for the map included).
    pub track_ms: f64,
    /// The wait for the map before or after this frame, milliseconds: of `track_ms`, for the
    /// shared map held by the free mapping thread; with a lagged schedule, for the local BA of
    /// the keyframe completed at this frame to finish (in lock-step, the whole BA).
    pub map_wait_ms: f64,
    /// With a lagged schedule (lock-step included), what was done for the keyframes completed at
    /// this frame (local mapping, loop closing), in order: in lock-step the one this frame made,
    /// else those made up to the lag's frames before; on the free mapping thread that is in
    /// [`RunReport::background`].
    pub keyframes: Vec<KeyframeReport>,
    /// Problems with its input that the run went on from (a missing right image, say).
    pub warnings: Vec<String>,
    /// Its reference keyframe and `frame_from_reference` when tracked: at the end of the run
    /// `camera_from_world` is recomposed from them and the keyframe's final pose.
    pub reference: Option<(KeyFrameId, Se3)>,
    /// The map of the atlas its pose is in ([`map::atlas`]): 0 for the run's first map, and a
    /// map merged into another counts as that one (in the [`RunReport`], after every merge).
    pub map: Option<MapIndex>,
    /// Keyframes in the map once the frame (and what was done for keyframes at it) is done.
    pub map_keyframes: usize,
    /// Map points in the map at the same moment.
    pub map_points: usize,
}

/// The result of a whole run.
#[derive(Clone, Debug)]
pub struct RunReport {
    /// One report per input frame, in order.
    pub frames: Vec<FrameReport>,
    /// Keyframes in the map at the end.
    pub keyframes: usize,
    /// Map points at the end.
    pub map_points: usize,
    /// The free mapping thread's report for each keyframe in order; with a lagged schedule, the
    /// reports of the keyframes still in flight after the last frame (the others are in
    /// [`FrameReport::keyframes`]).
    pub background: Vec<KeyframeReport>,
    /// A global BA still running when the last frame was done, waited for and written back.
    pub final_global_ba: Option<GlobalBaReport>,
    /// Seconds from the start of the run to the camera's first frame in hand: opening the
    /// sequence, the extractor's setup (a GPU context, its pipelines), the threads.
    pub setup_s: f64,
    /// Seconds from the camera's first frame in hand to the end of the run, final global BA
    /// included: what frames per second are computed over.
    pub wall_s: f64,
    /// Where extraction started: `cpu`, or `gpu (<adapter>)`; a fallback to the CPU mid-run is
    /// in the warnings of the frame where it happened.
    pub backend: String,
    /// Times tracking was lost and found its place again: by relocalization, or resumed against
    /// the keyframe it was lost from (see `tracking::tracker`).
    pub relocalizations: usize,
    /// Relocalizations the frames after them did not confirm
    /// ([`TrackerConfig::confirm_relocalization`]); the frames they placed have no pose
    /// ([`TrackingState::Relocalizing`]).
    pub refused_relocalizations: usize,
    /// Frames whose pose came from a second rigid motion among their matches that covered more of
    /// the image than the predicted one ([`tracking::tracker::Tracker::rival_motions`]).
    pub rival_motions: usize,
    /// The map at the end (for [`crate::map_file::save_map`]).
    pub map: SharedMap,
    /// Whether [`SystemConfig::stop`] ended the run before the last frame.
    pub stopped: bool,
}

impl RunReport {
    /// The estimated trajectory, `world_from_camera` with timestamps, of the frames tracked in the
    /// run's first map (with every map merged into it): one world.
    pub fn trajectory(&self) -> Trajectory {
        self.map_trajectory(0)
    }

    /// The trajectory of the frames tracked in map `map` of the atlas (in its own world).
    pub fn map_trajectory(&self, map: MapIndex) -> Trajectory {
        let (stamps, poses): (Vec<f64>, Vec<Se3>) = self
            .frames
            .iter()
            .filter(|f| f.map == Some(map))
            .filter_map(|f| f.camera_from_world.map(|p| (f.timestamp_s, p.inverse())))
            .unzip();
        Trajectory::from_stamped(stamps, poses).unwrap_or_else(|_| Trajectory::from_poses(Vec::new()))
    }

    /// The maps frames ended in, in order: 0 first when any frame is in it, then each map never
    /// merged into another that holds frames.
    pub fn frame_maps(&self) -> Vec<MapIndex> {
        let maps: BTreeSet<MapIndex> = self.frames.iter().filter_map(|f| f.map).collect();
        maps.into_iter().collect()
    }

    /// One pose per input frame in the run's first map, for the KITTI format: a frame without an
    /// estimate there repeats the last one (the identity before the first), as ORB-SLAM2's KITTI
    /// writer does for lost frames.
    pub fn every_frame_trajectory(&self) -> Trajectory {
        self.every_frame_map_trajectory(0)
    }

    /// [`RunReport::every_frame_trajectory`] for map `map` of the atlas.
    pub fn every_frame_map_trajectory(&self, map: MapIndex) -> Trajectory {
        let mut last = Se3::identity();
        let poses = self
            .frames
            .iter()
            .map(|f| {
                if let Some(p) = f.camera_from_world.filter(|_| f.map == Some(map)) {
                    last = p.inverse();
                }
                last
            })
            .collect();
        Trajectory::from_poses(poses)
    }

    /// What was done for each keyframe, in order, whichever thread did it.
    pub fn keyframe_reports(&self) -> impl Iterator<Item = &KeyframeReport> {
        self.frames.iter().flat_map(|f| &f.keyframes).chain(&self.background)
    }

    /// Local mapping of each keyframe.
    pub fn mapping_reports(&self) -> impl Iterator<Item = &MappingReport> {
        self.keyframe_reports().filter_map(|k| k.mapping.as_ref())
    }

    /// Detected loops, in order.
    pub fn loops(&self) -> impl Iterator<Item = &DetectedLoop> {
        self.keyframe_reports().filter_map(|k| k.loop_closure.as_ref())
    }

    /// Loop candidates refused because the new keyframe's neighbours did not confirm them, in
    /// order.
    pub fn refused_loops(&self) -> impl Iterator<Item = &RefusedLoop> {
        self.keyframe_reports().flat_map(|k| &k.refused_loops)
    }

    /// Seams of merges crossed again by the route away from the merge place (each closed by a
    /// global BA), in order.
    pub fn seams(&self) -> impl Iterator<Item = &SeamCrossing> {
        self.keyframe_reports().filter_map(|k| k.seam.as_ref())
    }

    /// The frame of the keyframe whose loop merged map `map` of the atlas into another (that
    /// keyframe may have been culled since), if it was merged.
    pub fn merged_at_frame(&self, map: usize) -> Option<usize> {
        self.keyframe_reports()
            .find(|k| k.merged_maps.is_some_and(|(merged, _)| merged == map))
            .and_then(|k| k.loop_closure.as_ref())
            .map(|l| l.frames.0)
    }

    /// Loop corrections, in order.
    pub fn loop_corrections(&self) -> impl Iterator<Item = &LoopCorrection> {
        self.keyframe_reports().filter_map(|k| k.loop_correction.as_ref())
    }

    /// Global bundle adjustments written back, in order (the one at the end last).
    pub fn global_bas(&self) -> impl Iterator<Item = &GlobalBaReport> {
        self.keyframe_reports().filter_map(|k| k.global_ba.as_ref()).chain(&self.final_global_ba)
    }

    /// Frames processed (not dropped).
    pub fn processed(&self) -> usize {
        self.frames.iter().filter(|f| !f.dropped).count()
    }

    /// Frames with a pose.
    pub fn tracked(&self) -> usize {
        self.frames.iter().filter(|f| f.camera_from_world.is_some()).count()
    }
}

/// Local mapping's view of tracking's camera: the rig, the close-depth threshold and the image
/// size of `camera`, the pyramid's `scales`, and whether frames have no depth (`monocular`).
pub fn mapper_camera(camera: &CameraSetup, scales: Vec<f32>, monocular: bool) -> MapperCamera {
    MapperCamera {
        camera: camera.rig.camera,
        bf: camera.rig.bf(),
        close_depth_m: camera.close_depth_m,
        scales,
        size: camera.size,
        monocular,
    }
}

/// What an observer of a run sees beside each frame's report ([`run_sequence_observed`]).
#[derive(Clone, Copy, Debug)]
pub struct FrameView<'a> {
    /// The map as it is once the frame is done (read-lock it briefly: tracking waits).
    pub map: &'a SharedMap,
    /// The frame's keypoints that tracking matched to map points, `(x, y)` in level-0 pixels of
    /// the rectified left (or only) image ([`Tracker::last_matches`](tracking::tracker::Tracker::last_matches)); empty for frames dropped
    /// or lost.
    pub matches: &'a [([f32; 2], MapPointId)],
}

/// Runs the whole sequence and reports every frame to `on_frame` as it is done.
pub fn run_sequence(
    sequence: Arc<Sequence>,
    setup: SequenceSetup,
    config: &SystemConfig,
    on_frame: &mut dyn FnMut(&FrameReport),
) -> Result<RunReport, SystemError> {
    run(sequence, setup, config, &mut |report, _| on_frame(report), false)
}

/// [`run_sequence`] for a viewer: each frame's report comes with a [`FrameView`] of the map and
/// of the keypoints the frame tracked.
pub fn run_sequence_observed(
    sequence: Arc<Sequence>,
    setup: SequenceSetup,
    config: &SystemConfig,
    on_frame: &mut dyn FnMut(&FrameReport, &FrameView<'_>),
) -> Result<RunReport, SystemError> {
    run(sequence, setup, config, on_frame, true)
}

impl FrameReport {
    /// Processed, and without a pose although the map had started: lost, or placed by a
    /// relocalization that the frames after it did not confirm (or that the run ended before
    /// confirming).
    pub fn is_lost(&self) -> bool {
        !self.dropped && matches!(self.state, TrackingState::Lost | TrackingState::Relocalizing)
    }

    /// Records the map's size once the frame is done, and the map of the atlas its pose is in.
    fn set_map_size(&mut self, map: &Map) {
        (self.map_keyframes, self.map_points) = (map.keyframe_count(), map.point_count());
        self.map = self.reference.and_then(|(k, _)| map.map_of(k));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn validate_refuses_what_a_run_cannot_start_with() {
        let stereo = SystemConfig::default();
        assert!(stereo.validate().is_ok(), "stereo without a vocabulary runs");
        let mono = SystemConfig { mode: Mode::Monocular, ..SystemConfig::default() };
        let Err(SystemError::Config(why)) = mono.validate() else { panic!("monocular without a vocabulary") };
        assert!(why.contains("monocular mode needs a vocabulary"), "{why}");
        let mut localizing = SystemConfig::default();
        localizing.tracker.localization_only = true;
        let Err(SystemError::Config(why)) = localizing.validate() else {
            panic!("localization without a map")
        };
        assert!(why.contains("needs a map"), "{why}");
        let from_map =
            SystemConfig { initial_map: Some(Arc::new(Map::default())), ..SystemConfig::default() };
        let Err(SystemError::Config(why)) = from_map.validate() else {
            panic!("a map without its vocabulary")
        };
        assert!(why.contains("vocabulary its keyframes were indexed with"), "{why}");
    }
}
