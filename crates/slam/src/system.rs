//! The running system: frames from a [`Sequence`] go through ORB extraction (left and right on
//! two threads), tracking and local mapping; with pipelining, frame N+1 is extracted on its own
//! thread while frame N is tracked and mapped. What follows each keyframe — local mapping, loop
//! detection and correction, the global BA a correction starts (on a thread of its own) — runs
//! in lock-step after the keyframe (deterministic) or, with [`SystemConfig::mapping_thread`], on
//! the mapping thread. In real-time mode
//! frames arrive at the camera rate and a frame that arrives while the system is still busy is
//! dropped when a newer one is there (the newest frame wins).

use std::collections::BTreeSet;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, OnceLock};
use std::time::{Duration, Instant};

use dataset_io::{Calibration, DatasetFormat, Sequence, Settings};
use geometry::{CalibratedCamera, Pinhole, RadTan, Se3, StereoRectification, StereoRig, Trajectory};
use loop_closing::{DetectedLoop, GlobalBaReport, LoopCorrection, RefusedLoop, SeamCrossing, Vocabulary};
use map::{KeyFrameId, Map, MapIndex, MapPointId, SharedMap};
use mapping::{LocalMapper, MapperCamera, MappingConfig, MappingReport};

pub use crate::keyframes::{GLOBAL_BA_JOIN_KEYFRAMES, KeyframeReport};
use crate::keyframes::{KeyframeWorker, WorkerConfig};
use orb_features::{ExtractError, OrbParams};
use tracking::frame::CameraSetup;
use tracking::mapping_status::MappingStatus;
use tracking::tracker::{ConfirmedFrame, Tracker, TrackerConfig, TrackingState};
use vx_graph::{Profiler, Target};

use crate::extraction::{Extracted, Extraction, Outcome};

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
    /// Process only the first this many frames of the sequence.
    pub max_frames: Option<usize>,
    /// Run local mapping on its own thread beside tracking, as ORB-SLAM2 does, instead of in
    /// lock-step after each keyframe. Tracking then holds keyframes back while mapping is busy
    /// and interrupts its local BA, as ORB-SLAM2's does (`tracking::mapping_status`). Faster
    /// where cores are free, but the trajectory then depends on thread timing (lock-step is the
    /// deterministic mode).
    pub mapping_thread: bool,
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
    /// Of `track_ms`, the wait for the shared map held by local mapping or loop correction
    /// (zero in lock-step mode), milliseconds.
    pub map_wait_ms: f64,
    /// In lock-step mode, what was done for the keyframe it made (local mapping, loop closing);
    /// with a mapping thread that is in [`RunReport::background`].
    pub keyframe: Option<KeyframeReport>,
    /// Problems with its input that the run went on from (a missing right image, say).
    pub warnings: Vec<String>,
    /// Its reference keyframe and `frame_from_reference` when tracked: at the end of the run
    /// `camera_from_world` is recomposed from them and the keyframe's final pose.
    pub reference: Option<(KeyFrameId, Se3)>,
    /// The map of the atlas its pose is in ([`map::atlas`]): 0 for the run's first map, and a
    /// map merged into another counts as that one (in the [`RunReport`], after every merge).
    pub map: Option<MapIndex>,
    /// Keyframes in the map once the frame (and, in lock-step mode, its keyframe's local mapping
    /// and loop closing) is done.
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
    /// With a mapping thread, its report for each keyframe in order (in lock-step mode each
    /// keyframe's [`FrameReport`] carries it instead).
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
        self.frames.iter().filter_map(|f| f.keyframe.as_ref()).chain(&self.background)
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

/// Whether a stop flag ([`SystemConfig::stop`]) is there and up.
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

fn raised(flag: Option<&Arc<AtomicBool>>) -> bool {
    flag.is_some_and(|f| f.load(Ordering::Relaxed))
}

/// Frames as a camera delivers them: every one in order, or in real time with drops.
struct Camera {
    frames: dataset_io::Prefetch,
    /// Ends the stream when raised.
    stop: Option<Arc<AtomicBool>>,
    /// Frames in the run.
    count: usize,
    next: usize,
    rate_hz: Option<f64>,
    /// When the first frame was in hand: the stream starts then, once the system is set up (a
    /// GPU context and its pipelines can take longer than a frame period to create). Shared
    /// with the run, which times its frames from then.
    start: Arc<OnceLock<Instant>>,
}

impl Camera {
    /// The next frame to process (its position in the sequence and its decoded images) and the
    /// positions dropped before it.
    fn next(&mut self) -> Option<(usize, Result<dataset_io::Frame, dataset_io::Error>, Vec<usize>)> {
        if raised(self.stop.as_ref()) {
            return None;
        }
        let mut dropped = Vec::new();
        loop {
            let frame = self.frames.next()?;
            // The stream starts with its first frame in hand (the reader decodes ahead of it).
            let start = *self.start.get_or_init(Instant::now);
            let index = self.next;
            self.next += 1;
            let Some(rate) = self.rate_hz else { return Some((index, frame, dropped)) };
            let arrival = |i: usize| Duration::from_secs_f64(i as f64 / rate);
            let now = start.elapsed();
            if now < arrival(index) {
                std::thread::sleep(arrival(index) - now);
                return Some((index, frame, dropped));
            }
            // Already here: keep it only if the next one has not arrived yet.
            if self.next >= self.count || start.elapsed() < arrival(self.next) {
                return Some((index, frame, dropped));
            }
            dropped.push(index);
        }
    }
}

/// What an observer of a run sees beside each frame's report ([`run_sequence_observed`]).
#[derive(Clone, Copy, Debug)]
pub struct FrameView<'a> {
    /// The map as it is once the frame is done (read-lock it briefly: tracking waits).
    pub map: &'a SharedMap,
    /// The frame's keypoints that tracking matched to map points, `(x, y)` in level-0 pixels of
    /// the rectified left (or only) image ([`Tracker::last_matches`]); empty for frames dropped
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

fn run(
    sequence: Arc<Sequence>,
    setup: SequenceSetup,
    config: &SystemConfig,
    on_frame: &mut dyn FnMut(&FrameReport, &FrameView<'_>),
    with_matches: bool,
) -> Result<RunReport, SystemError> {
    let start = Instant::now();
    let stream_start = Arc::new(OnceLock::new());
    let count = config.max_frames.map_or(sequence.len(), |n| n.min(sequence.len()));
    let timestamps: Vec<f64> = sequence.frames()[..count].iter().map(|f| f.timestamp_s).collect();
    let mut camera = Camera {
        frames: sequence.prefetch(0..count, 4)?,
        stop: config.stop.clone(),
        count,
        next: 0,
        rate_hz: config.realtime_rate_hz,
        start: Arc::clone(&stream_start),
    };
    let profiler = config.profiler.clone().unwrap_or_else(|| Arc::new(Profiler::new(false)));
    let mut extraction = Extraction::new(setup.clone(), config.mode, config.backend, Arc::clone(&profiler))?;
    let backend = extraction.backend.clone();
    let localizing = config.tracker.localization_only;
    if localizing && config.initial_map.is_none() {
        return Err(SystemError::Config("localization only needs a map to localize in (a map file)".into()));
    }
    if config.initial_map.is_some() && config.vocabulary.is_none() {
        return Err(SystemError::Config(
            "starting from a map needs the vocabulary its keyframes were indexed with".into(),
        ));
    }
    if config.mode == Mode::Monocular && config.vocabulary.is_none() {
        return Err(SystemError::Config(
            "monocular mode needs a vocabulary: new points are matched between keyframes through its \
             direct index (use --vocabulary builtin or a file)"
                .into(),
        ));
    }
    let monocular = config.mode == Mode::Monocular;
    let mut tracker = Tracker::new(TrackerConfig { monocular, ..config.tracker });
    if let Some(map) = &config.initial_map {
        tracker = tracker.with_map(Map::clone(map));
    }
    if let Some(v) = &config.vocabulary {
        tracker = tracker.with_vocabulary(Arc::clone(v) as Arc<dyn map::bow::BowEncoder>);
    }
    // Beside a mapping thread, tracking holds keyframes back while mapping is busy and
    // interrupts its local BA, as ORB-SLAM2 does; in lock-step mapping is always idle.
    let mapping_status = config.mapping_thread.then(MappingStatus::new);
    if let Some(status) = &mapping_status {
        tracker = tracker.with_mapping_status(status.clone());
    }
    // The extractor's own scales (a running product, as ORB-SLAM2's), not powers.
    let scales = setup.orb.scales();
    let mapper_camera = mapper_camera(&setup.camera, scales, monocular);
    let mapper = config.mapping.filter(|_| !localizing).map(|c| {
        let mut mapper = LocalMapper::new(mapper_camera.clone(), c);
        if let Some(stop) = &config.stop {
            mapper = mapper.with_abort(Arc::clone(stop));
        }
        if let Some(status) = &mapping_status {
            mapper = mapper.with_abort(status.interrupt_flag()).with_queue(status.waiting_counter());
        }
        mapper
    });
    let worker = KeyframeWorker::new(
        WorkerConfig {
            detect_loops: config.vocabulary.is_some() && !localizing,
            correct_loops: config.loop_correction,
            confirm_loops: config.confirm_loops,
            global_ba: config.global_ba,
            join_when_done: config.mapping_thread,
        },
        mapper_camera,
        mapper,
    );
    let raw_from_rectified = setup.rectification.as_ref().map(|r| {
        Se3::from_parts(
            geometry::nalgebra::Translation3::identity(),
            geometry::nalgebra::UnitQuaternion::from_rotation_matrix(&r.rectified_from_left.inverse()),
        )
    });
    let is_stopped = || raised(config.stop.as_ref());
    let mut reports = Vec::with_capacity(count);
    let mut background = Vec::new();
    let mut final_global_ba = None;
    let shared = tracker.shared_map();
    std::thread::scope(|scope| -> Result<(), SystemError> {
        // With a mapping thread, keyframes go to it through a channel; without, they are mapped
        // in lock-step before the next frame is tracked.
        let mut mapping_thread = None;
        let mut lock_step = None;
        if config.mapping_thread {
            let (sender, receiver) = crossbeam_channel::unbounded::<(KeyFrameId, u64)>();
            let (shared, mut worker, stop) = (shared.clone(), worker, config.stop.clone());
            let stopped = move || raised(stop.as_ref());
            let profiler = Arc::clone(&profiler);
            let status = mapping_status.clone().unwrap_or_default();
            let handle = scope.spawn(move || {
                let reports: Vec<_> = receiver
                    .into_iter()
                    .take_while(|_| !stopped())
                    .map(|(kf, frame_no)| {
                        let start = profiler.now_ns();
                        status.started();
                        let report = worker.process(&shared, kf);
                        status.finished();
                        let end = profiler.now_ns();
                        profiler.record_span("keyframes", "keyframe", Target::Cpu, frame_no, start, end);
                        report
                    })
                    .collect();
                (reports, if stopped() { worker.cancel() } else { worker.finish(&shared) })
            });
            mapping_thread = Some((sender, handle));
        } else {
            lock_step = Some(worker);
        }
        let keyframes = mapping_thread.as_ref().map(|(sender, _)| sender.clone());
        let mut finish = |tracker: &mut Tracker, outcome: Outcome, dropped: Vec<usize>| {
            for index in dropped {
                let mut report = dropped_report(index, timestamps[index], tracker.state());
                report.set_map_size(&shared.read());
                on_frame(&report, &FrameView { map: &shared, matches: &[] });
                reports.push(report);
            }
            let extracted = match outcome {
                Outcome::Frame(extracted) => *extracted,
                Outcome::Unusable(index, warning) => {
                    let mut report = dropped_report(index, timestamps[index], tracker.state());
                    report.warnings.push(format!("{warning}; frame {index} skipped"));
                    report.set_map_size(&shared.read());
                    on_frame(&report, &FrameView { map: &shared, matches: &[] });
                    reports.push(report);
                    return;
                }
            };
            let (frame_no, tracking_start) = (extracted.frame.index as u64, profiler.now_ns());
            let resets = tracker.resets();
            let (mut report, confirmed) = track(tracker, extracted);
            if !confirmed.is_empty() {
                // A relocalization's probation ended: the frames it held get their poses.
                let map = shared.read();
                for c in confirmed {
                    let Some(held) = reports.iter_mut().rev().find(|r| r.index == c.index) else { continue };
                    held.state = TrackingState::Ok;
                    held.reference = Some((c.reference, c.frame_from_reference));
                    held.camera_from_world = map.keyframe_pose(c.reference).map(|reference| {
                        let pose = c.frame_from_reference * reference;
                        raw_from_rectified.map_or(pose, |raw_from_rectified| raw_from_rectified * pose)
                    });
                }
            }
            if tracker.resets() != resets {
                // A monocular map was thrown away: earlier poses were in its world.
                for earlier in reports.iter_mut() {
                    earlier.camera_from_world = None;
                    earlier.reference = None;
                }
            }
            profiler.record_span(
                "tracking",
                "track",
                Target::Cpu,
                frame_no,
                tracking_start,
                profiler.now_ns(),
            );
            // Poses of the rectified camera are reported for the raw left camera.
            if let Some(raw_from_rectified) = raw_from_rectified {
                report.camera_from_world = report.camera_from_world.map(|p| raw_from_rectified * p);
            }
            if report.new_keyframe
                && let Some(kf) = tracker.reference_keyframe()
            {
                if let Some(sender) = &keyframes {
                    if let Some(status) = &mapping_status {
                        status.queued();
                    }
                    let _ = sender.send((kf, frame_no));
                } else if let Some(worker) = lock_step.as_mut() {
                    let start = profiler.now_ns();
                    report.keyframe = Some(worker.process(&shared, kf));
                    profiler.record_span(
                        "keyframes",
                        "keyframe",
                        Target::Cpu,
                        frame_no,
                        start,
                        profiler.now_ns(),
                    );
                }
            }
            report.set_map_size(&shared.read());
            let matches = if with_matches { tracker.last_matches() } else { Vec::new() };
            on_frame(&report, &FrameView { map: &shared, matches: &matches });
            reports.push(report);
        };
        // Monocular: the frames offered to the initializer get twice the features. Whether frame
        // m (counting the frames extracted) is one is decided by the tracker's state after frame
        // m − 2, the newest a pipelined extraction can wait for without losing its overlap, so
        // that the choice, and the trajectory, are the same with and without pipelining.
        let (state_sender, state_receiver) = crossbeam_channel::unbounded::<bool>();
        let mut initializing = InitialFrames { receiver: state_receiver, extracted: 0, monocular };
        let report_state = |tracker: &Tracker| {
            if monocular {
                let _ = state_sender.send(tracker.state() == TrackingState::NotInitialized);
            }
        };
        if config.pipeline {
            std::thread::scope(|scope| -> Result<(), SystemError> {
                // The channel lives inside the scope: if tracking returns early or panics, the
                // receiver goes first and the producer, blocked on a full channel, wakes and exits.
                let (sender, receiver) = crossbeam_channel::bounded::<(Outcome, Vec<usize>)>(1);
                let producer = scope.spawn(move || {
                    while let Some((index, frame, dropped)) = camera.next() {
                        let outcome = extraction.outcome(index, frame, initializing.next());
                        if sender.send((outcome, dropped)).is_err() {
                            break;
                        }
                    }
                });
                for (outcome, dropped) in receiver {
                    finish(&mut tracker, outcome, dropped);
                    report_state(&tracker);
                }
                producer.join().map_err(|_| SystemError::Thread("extraction"))
            })?;
        } else {
            while let Some((index, frame, dropped)) = camera.next() {
                let outcome = extraction.outcome(index, frame, initializing.next());
                finish(&mut tracker, outcome, dropped);
                report_state(&tracker);
            }
        }
        // The last sender goes (`finish` only borrowed it), so the mapping thread sees the end.
        drop(keyframes);
        if let Some((sender, handle)) = mapping_thread {
            // The thread maps what is queued, then ends.
            drop(sender);
            (background, final_global_ba) =
                handle.join().map_err(|_| SystemError::Thread("local mapping"))?;
        } else if let Some(worker) = lock_step.as_mut() {
            final_global_ba = if is_stopped() { worker.cancel() } else { worker.finish(&shared) };
        }
        Ok(())
    })?;
    let stopped = is_stopped() && reports.len() < count;
    let map = tracker.map();
    // ORB-SLAM2's final trajectory: every tracked frame where its reference keyframe ended up
    // (after local BA and loop corrections), not where tracking first put it.
    for report in &mut reports {
        report.map = report.reference.and_then(|(k, _)| map.map_of(k));
        if let Some((k, frame_from_reference)) = report.reference
            && let Some(reference) = map.keyframe_pose(k)
        {
            let mut pose = frame_from_reference * reference;
            pose.rotation.renormalize();
            report.camera_from_world = Some(match raw_from_rectified {
                Some(raw_from_rectified) => raw_from_rectified * pose,
                None => pose,
            });
        }
    }
    Ok(RunReport {
        frames: reports,
        keyframes: map.keyframe_count(),
        map_points: map.point_count(),
        background,
        final_global_ba,
        setup_s: stream_start.get().map_or(0.0, |s| s.duration_since(start).as_secs_f64()),
        wall_s: stream_start.get().copied().unwrap_or(start).elapsed().as_secs_f64(),
        backend,
        relocalizations: tracker.relocalizations(),
        refused_relocalizations: tracker.refused_relocalizations(),
        rival_motions: tracker.rival_motions(),
        map: tracker.shared_map(),
        stopped,
    })
}

/// Which extracted frames go to the monocular initializer (see `run_sequence`).
struct InitialFrames {
    /// Per tracked (or skipped) frame, in order: whether the tracker was still initializing.
    receiver: crossbeam_channel::Receiver<bool>,
    extracted: usize,
    monocular: bool,
}

impl InitialFrames {
    /// Whether the next frame to extract is one for the initializer.
    fn next(&mut self) -> bool {
        let m = self.extracted;
        self.extracted += 1;
        // Frame m waits for the state after frame m − 2; a closed channel means the run ends.
        self.monocular && (m < 2 || self.receiver.recv().unwrap_or(false))
    }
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

fn dropped_report(index: usize, timestamp_s: f64, state: TrackingState) -> FrameReport {
    FrameReport {
        index,
        timestamp_s,
        dropped: true,
        state,
        camera_from_world: None,
        tracked_points: 0,
        new_keyframe: false,
        extract_ms: 0.0,
        track_ms: 0.0,
        map_wait_ms: 0.0,
        keyframe: None,
        warnings: Vec::new(),
        reference: None,
        map: None,
        map_keyframes: 0,
        map_points: 0,
    }
}

/// Tracks one frame: its report, and the earlier frames it confirmed (a relocalization's
/// probation, [`TrackingState::Relocalizing`]).
fn track(tracker: &mut Tracker, extracted: Extracted) -> (FrameReport, Vec<ConfirmedFrame>) {
    let Extracted { frame, extract_ms, warnings } = extracted;
    let (index, timestamp_s) = (frame.index, frame.timestamp_s);
    let start = Instant::now();
    let result = tracker.track(frame);
    let reference = result.camera_from_world.and(tracker.last_reference());
    let report = FrameReport {
        index,
        timestamp_s,
        dropped: false,
        state: result.state,
        camera_from_world: result.camera_from_world,
        tracked_points: result.tracked_points,
        new_keyframe: result.new_keyframe,
        extract_ms,
        track_ms: start.elapsed().as_secs_f64() * 1e3,
        map_wait_ms: result.map_wait.as_secs_f64() * 1e3,
        keyframe: None,
        warnings,
        reference,
        map: None,
        map_keyframes: 0,
        map_points: 0,
    };
    (report, result.confirmed)
}
