//! One run over a sequence, in named steps: the tracker and the keyframe worker built from the
//! configuration ([`tracker`], [`keyframe_worker`]), the frames fed from the camera through
//! extraction ([`feed`], the next frame extracted on a thread of its own with pipelining), each
//! frame's report made and its keyframe handed on ([`FrameSink`], [`Keyframes`]), and the final
//! trajectory read off the map ([`final_poses`]).

use std::sync::atomic::AtomicBool;
use std::sync::{Arc, OnceLock};
use std::thread::{Scope, ScopedJoinHandle};
use std::time::Instant;

use crossbeam_channel::Sender;
use dataset_io::Sequence;
use geometry::Se3;
use geometry::nalgebra::{Translation3, UnitQuaternion};
use loop_closing::GlobalBaReport;
use map::{KeyFrameId, Map, SharedMap};
use mapping::{LocalMapper, MapperCamera};
use tracking::mapping_status::MappingStatus;
use tracking::tracker::{ConfirmedFrame, Tracker, TrackerConfig, TrackingState};
use vx_graph::{Profiler, Target};

use super::camera::{Camera, raised};
use super::lagged::Lagged;
use super::{
    FrameReport, FrameView, MappingSchedule, Mode, RunReport, SequenceSetup, SystemConfig, SystemError,
    mapper_camera,
};
use crate::extraction::{Extracted, Extraction, Outcome};
use crate::keyframes::{KeyframeReport, KeyframeWorker, WorkerConfig};

/// Runs `config` over `sequence`, each frame's report to `on_frame` as it is done (with the
/// tracked keypoints when `with_matches`).
pub(super) fn run(
    sequence: Arc<Sequence>,
    setup: SequenceSetup,
    config: &SystemConfig,
    on_frame: &mut dyn FnMut(&FrameReport, &FrameView<'_>),
    with_matches: bool,
) -> Result<RunReport, SystemError> {
    config.validate()?;
    let start = Instant::now();
    let stream_start = Arc::new(OnceLock::new());
    let count = config.max_frames.map_or(sequence.len(), |n| n.min(sequence.len()));
    let timestamps: Vec<f64> = sequence.frames()[..count].iter().map(|f| f.timestamp_s).collect();
    let frames = sequence.prefetch(0..count, 4)?;
    let pace = (config.realtime_rate_hz, config.kept_frames.clone());
    let camera = Camera::new(frames, count, pace, config.stop.clone(), Arc::clone(&stream_start));
    let profiler = config.profiler.clone().unwrap_or_else(|| Arc::new(Profiler::new(false)));
    let extraction = Extraction::new(setup.clone(), config.mode, config.backend, Arc::clone(&profiler))?;
    let backend = extraction.backend.clone();
    let monocular = config.mode == Mode::Monocular;
    // Beside the free mapping thread, tracking holds keyframes back while mapping is busy, as
    // ORB-SLAM2 does. Lagged, a keyframe is never held back (one made while a BA is in flight is
    // mapped in a hurry): "busy" would last the lag's frames, and a keyframe refused in a sharp
    // turn leaves the next frame nothing to track.
    let mapping_status = MappingStatus::new();
    let free = config.mapping_schedule == MappingSchedule::Free;
    let mut tracker = tracker(config, free.then_some(&mapping_status));
    // The extractor's own scales (a running product, as ORB-SLAM2's), not powers.
    let mapper_camera = mapper_camera(&setup.camera, setup.orb.scales(), monocular);
    let worker = keyframe_worker(config, mapper_camera, &mapping_status);
    let raw_from_rectified = raw_from_rectified(&setup);
    let is_stopped = || raised(config.stop.as_ref());
    let shared = tracker.shared_map();
    let (mut reports, background, final_global_ba) = std::thread::scope(|scope| {
        // On the free mapping thread, keyframes go to it through a channel; lagged, each is
        // begun after its frame and completed at its fixed point.
        let mut keyframes = match config.mapping_schedule {
            MappingSchedule::Free => {
                Keyframes::spawn(scope, &shared, worker, config.stop.clone(), &profiler, mapping_status)
            }
            // A monocular map, whose points come from local mapping alone, maps in lock-step.
            MappingSchedule::Lagged(lag) => {
                Keyframes::Lagged(Box::new(Lagged::new(worker, if monocular { 0 } else { lag })))
            }
        };
        let mut sink = FrameSink {
            timestamps: &timestamps,
            shared: &shared,
            profiler: &profiler,
            raw_from_rectified,
            keyframes: &mut keyframes,
            on_frame,
            with_matches,
            reports: Vec::with_capacity(count),
        };
        feed(
            camera,
            extraction,
            monocular,
            config.pipeline,
            &mut tracker,
            &mut |tracker, outcome, dropped| sink.finish(tracker, outcome, dropped),
        )?;
        let reports = sink.reports;
        let last_frame = reports.last().map_or(0, |r| r.index as u64);
        let (background, final_global_ba) = keyframes.finish(&shared, &profiler, last_frame, is_stopped())?;
        Ok::<_, SystemError>((reports, background, final_global_ba))
    })?;
    let stopped = is_stopped() && reports.len() < count;
    let map = tracker.map();
    final_poses(&mut reports, &map, raw_from_rectified);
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

/// The tracker of `config`: its thresholds, the map and vocabulary it starts with, and
/// mapping's status as its keyframe decision reads it (none: never busy).
pub(super) fn tracker(config: &SystemConfig, mapping_status: Option<&MappingStatus>) -> Tracker {
    let monocular = config.mode == Mode::Monocular;
    let mut tracker = Tracker::new(TrackerConfig { monocular, ..config.tracker });
    if let Some(map) = &config.initial_map {
        tracker = tracker.with_map(Map::clone(map));
    }
    if let Some(v) = &config.vocabulary {
        tracker = tracker.with_vocabulary(Arc::clone(v) as Arc<dyn map::bow::BowEncoder>);
    }
    match mapping_status {
        Some(status) => tracker.with_mapping_status(status.clone()),
        None => tracker,
    }
}

/// What follows each keyframe under `config`: local mapping (none when only localizing or when
/// `config.mapping` is `None`; it aborts on the stop flag and, on the free mapping thread, when
/// tracking interrupts it or hurries while keyframes queue), loop detection and correction, the
/// global BA.
pub(super) fn keyframe_worker(
    config: &SystemConfig,
    camera: MapperCamera,
    mapping_status: &MappingStatus,
) -> KeyframeWorker {
    let free = config.mapping_schedule == MappingSchedule::Free;
    let localizing = config.tracker.localization_only;
    let mapper = config.mapping.filter(|_| !localizing).map(|c| {
        let mut mapper = LocalMapper::new(camera.clone(), c);
        if let Some(stop) = &config.stop {
            mapper = mapper.with_abort(Arc::clone(stop));
        }
        if free {
            mapper = mapper
                .with_abort(mapping_status.interrupt_flag())
                .with_queue(mapping_status.waiting_counter());
        }
        mapper
    });
    KeyframeWorker::new(
        WorkerConfig {
            detect_loops: config.vocabulary.is_some() && !localizing,
            correct_loops: config.loop_correction,
            confirm_loops: config.confirm_loops,
            global_ba: config.global_ba,
            join_when_done: free,
        },
        camera,
        mapper,
    )
}

/// The raw left camera's pose from the rectified one's, for a sequence rectified on the fly
/// (poses are reported for the raw left camera); `None` when the images come rectified.
fn raw_from_rectified(setup: &SequenceSetup) -> Option<Se3> {
    setup.rectification.as_ref().map(|r| {
        Se3::from_parts(
            Translation3::identity(),
            UnitQuaternion::from_rotation_matrix(&r.rectified_from_left.inverse()),
        )
    })
}

/// A rectified camera's `camera_from_world` as the raw left camera's, the pose reported.
fn raw_pose(raw_from_rectified: Option<Se3>, pose: Se3) -> Se3 {
    raw_from_rectified.map_or(pose, |raw_from_rectified| raw_from_rectified * pose)
}

/// Feeds every frame of `camera` through `extraction` to `each`, with the tracker. With
/// `pipeline`, the next frame is extracted on a thread of its own while `each` tracks this one.
///
/// Monocular: the frames offered to the initializer get twice the features. Whether frame m
/// (counting the frames extracted) is one is decided by the tracker's state after frame m − 2,
/// the newest a pipelined extraction can wait for without losing its overlap, so that the
/// choice, and the trajectory, are the same with and without pipelining.
fn feed(
    mut camera: Camera,
    mut extraction: Extraction,
    monocular: bool,
    pipeline: bool,
    tracker: &mut Tracker,
    each: &mut dyn FnMut(&mut Tracker, Outcome, Vec<usize>),
) -> Result<(), SystemError> {
    let (state_sender, state_receiver) = crossbeam_channel::unbounded::<bool>();
    let mut initializing = InitialFrames { receiver: state_receiver, extracted: 0, monocular };
    let report_state = |tracker: &Tracker| {
        if monocular {
            let _ = state_sender.send(tracker.state() == TrackingState::NotInitialized);
        }
    };
    if !pipeline {
        while let Some((index, frame, dropped)) = camera.next() {
            let outcome = extraction.outcome(index, frame, initializing.next());
            each(tracker, outcome, dropped);
            report_state(tracker);
        }
        return Ok(());
    }
    std::thread::scope(|scope| -> Result<(), SystemError> {
        // The channel lives inside the scope: if tracking returns early or panics, the receiver
        // goes first and the producer, blocked on a full channel, wakes and exits.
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
            each(tracker, outcome, dropped);
            report_state(tracker);
        }
        producer.join().map_err(|_| SystemError::Thread("extraction"))
    })
}

/// Where the keyframes tracking makes go.
pub(super) enum Keyframes<'scope> {
    /// To the mapping thread, through a channel.
    Thread {
        /// The mapping thread's queue.
        sender: Sender<(KeyFrameId, u64)>,
        /// Shared with tracking, which holds keyframes back while mapping is busy.
        status: MappingStatus,
        /// Its reports for each keyframe and the global BA it finished with.
        handle: ScopedJoinHandle<'scope, (Vec<KeyframeReport>, Option<GlobalBaReport>)>,
    },
    /// Begun after the frame that made them, completed at a point fixed by the frame sequence
    /// (deterministic; lag 0 is lock-step).
    Lagged(Box<Lagged>),
}

impl<'scope> Keyframes<'scope> {
    /// Starts the mapping thread in `scope`: it runs `worker` on each keyframe queued, until the
    /// queue closes or `stop` goes up, each on the profiler's `keyframes` track.
    fn spawn<'env>(
        scope: &'scope Scope<'scope, 'env>,
        shared: &SharedMap,
        mut worker: KeyframeWorker,
        stop: Option<Arc<AtomicBool>>,
        profiler: &Arc<Profiler>,
        status: MappingStatus,
    ) -> Self {
        let (sender, receiver) = crossbeam_channel::unbounded::<(KeyFrameId, u64)>();
        let (shared, profiler, thread_status) = (Arc::clone(shared), Arc::clone(profiler), status.clone());
        let stopped = move || raised(stop.as_ref());
        let handle = scope.spawn(move || {
            let reports: Vec<_> = receiver
                .into_iter()
                .take_while(|_| !stopped())
                .map(|(kf, frame_no)| {
                    let start = profiler.now_ns();
                    thread_status.started();
                    let report = worker.process(&shared, kf);
                    thread_status.finished();
                    let end = profiler.now_ns();
                    profiler.record_span("keyframes", "keyframe", Target::Cpu, frame_no, start, end);
                    report
                })
                .collect();
            (reports, if stopped() { worker.cancel() } else { worker.finish(&shared) })
        });
        Self::Thread { sender, status, handle }
    }

    /// Before a frame is tracked: lagged keyframes whose point has come are completed (their
    /// reports returned).
    fn before_frame(
        &mut self,
        shared: &SharedMap,
        profiler: &Profiler,
        frame_no: u64,
    ) -> Vec<KeyframeReport> {
        match self {
            Self::Thread { .. } => Vec::new(),
            Self::Lagged(lagged) => lagged.before_frame(shared, profiler, frame_no),
        }
    }

    /// Hands keyframe `kf` of frame `frame_no` on: queued for the mapping thread, or begun (the
    /// reports of keyframes completed now returned: this one, without a lag).
    fn add(
        &mut self,
        shared: &SharedMap,
        profiler: &Profiler,
        kf: KeyFrameId,
        frame_no: u64,
    ) -> Vec<KeyframeReport> {
        match self {
            Self::Thread { sender, status, .. } => {
                status.queued();
                let _ = sender.send((kf, frame_no));
                Vec::new()
            }
            Self::Lagged(lagged) => lagged.add(shared, profiler, kf, frame_no),
        }
    }

    /// After the last frame, frame `frame_no`: the mapping thread maps what is queued and ends,
    /// or the lagged keyframes in flight are completed and the worker finishes; the keyframe
    /// reports made after the last frame's and the last global BA (abandoned when `stopped`).
    fn finish(
        self,
        shared: &SharedMap,
        profiler: &Profiler,
        frame_no: u64,
        stopped: bool,
    ) -> Result<(Vec<KeyframeReport>, Option<GlobalBaReport>), SystemError> {
        match self {
            Self::Thread { sender, handle, .. } => {
                drop(sender);
                handle.join().map_err(|_| SystemError::Thread("local mapping"))
            }
            Self::Lagged(lagged) => Ok(lagged.finish(shared, profiler, frame_no, stopped)),
        }
    }
}

/// Makes each frame's report: tracks it, places the frames a relocalization's probation held,
/// hands its keyframe on, and shows the report to the observer.
struct FrameSink<'a, 'scope> {
    timestamps: &'a [f64],
    shared: &'a SharedMap,
    profiler: &'a Profiler,
    /// Poses of the rectified camera are reported for the raw left camera.
    raw_from_rectified: Option<Se3>,
    keyframes: &'a mut Keyframes<'scope>,
    on_frame: &'a mut dyn FnMut(&FrameReport, &FrameView<'_>),
    with_matches: bool,
    /// Every frame's report so far, in order.
    reports: Vec<FrameReport>,
}

impl FrameSink<'_, '_> {
    /// Reports the frames `dropped` before this one, then tracks it (or reports it skipped
    /// when its images were unusable).
    fn finish(&mut self, tracker: &mut Tracker, outcome: Outcome, dropped: Vec<usize>) {
        for index in dropped {
            self.skipped(tracker, index, None);
        }
        let extracted = match outcome {
            Outcome::Frame(extracted) => *extracted,
            Outcome::Unusable(index, warning) => {
                self.skipped(tracker, index, Some(format!("{warning}; frame {index} skipped")));
                return;
            }
        };
        let frame_no = extracted.frame.index as u64;
        let completed = self.keyframes.before_frame(self.shared, self.profiler, frame_no);
        let tracking_start = self.profiler.now_ns();
        let resets = tracker.resets();
        let (mut report, confirmed) = track(tracker, extracted);
        self.confirm(&confirmed);
        if tracker.resets() != resets {
            // A monocular map was thrown away: earlier poses were in its world.
            for earlier in &mut self.reports {
                earlier.camera_from_world = None;
                earlier.reference = None;
            }
        }
        self.profiler.record_span(
            "tracking",
            "track",
            Target::Cpu,
            frame_no,
            tracking_start,
            self.profiler.now_ns(),
        );
        report.camera_from_world = report.camera_from_world.map(|p| raw_pose(self.raw_from_rectified, p));
        report.keyframes = completed;
        if report.new_keyframe
            && let Some(kf) = tracker.reference_keyframe()
        {
            report.keyframes.extend(self.keyframes.add(self.shared, self.profiler, kf, frame_no));
        }
        report.map_wait_ms +=
            report.keyframes.iter().filter_map(|k| k.mapping).map(|m| m.ba_wait_ms).sum::<f64>();
        report.set_map_size(&self.shared.read());
        let matches = if self.with_matches { tracker.last_matches() } else { Vec::new() };
        (self.on_frame)(&report, &FrameView { map: self.shared, matches: &matches });
        self.reports.push(report);
    }

    /// Reports frame `index` as not tracked (dropped by the camera, or unusable: `warning`).
    fn skipped(&mut self, tracker: &Tracker, index: usize, warning: Option<String>) {
        let mut report = dropped_report(index, self.timestamps[index], tracker.state());
        report.warnings.extend(warning);
        report.set_map_size(&self.shared.read());
        (self.on_frame)(&report, &FrameView { map: self.shared, matches: &[] });
        self.reports.push(report);
    }

    /// A relocalization's probation ended: the frames it held get their poses.
    fn confirm(&mut self, confirmed: &[ConfirmedFrame]) {
        if confirmed.is_empty() {
            return;
        }
        let map = self.shared.read();
        for c in confirmed {
            let Some(held) = self.reports.iter_mut().rev().find(|r| r.index == c.index) else { continue };
            held.state = TrackingState::Ok;
            held.reference = Some((c.reference, c.frame_from_reference));
            held.camera_from_world = map.keyframe_pose(c.reference).map(|reference| {
                let pose = c.frame_from_reference * reference;
                raw_pose(self.raw_from_rectified, pose)
            });
        }
    }
}

/// ORB-SLAM2's final trajectory: every tracked frame where its reference keyframe ended up
/// (after local BA and loop corrections), not where tracking first put it, with the map of the
/// atlas it is in.
pub(super) fn final_poses(reports: &mut [FrameReport], map: &Map, raw_from_rectified: Option<Se3>) {
    for report in reports {
        report.map = report.reference.and_then(|(k, _)| map.map_of(k));
        if let Some((k, frame_from_reference)) = report.reference
            && let Some(reference) = map.keyframe_pose(k)
        {
            let mut pose = frame_from_reference * reference;
            pose.rotation.renormalize();
            report.camera_from_world = Some(raw_pose(raw_from_rectified, pose));
        }
    }
}

/// Which extracted frames go to the monocular initializer (see [`feed`]).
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
        keyframes: Vec::new(),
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
        keyframes: Vec::new(),
        warnings,
        reference,
        map: None,
        map_keyframes: 0,
        map_points: 0,
    };
    (report, result.confirmed)
}
