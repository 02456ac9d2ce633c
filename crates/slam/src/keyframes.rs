//! What happens to each new keyframe after tracking made it, in ORB-SLAM2's order: local mapping,
//! loop detection, loop correction, and the global bundle adjustment a correction starts; after
//! a merge of two maps, also the global bundle adjustment that closes the merge's seam where a
//! keyframe crosses it (`loop_closing::seam`).
//!
//! One [`KeyframeWorker`] does it all: in two halves on the lagged schedule
//! ([`KeyframeWorker::begin`], [`KeyframeWorker::complete`], called by `system::lagged` at
//! points the frame sequence fixes), in one ([`KeyframeWorker::process`]) on the free mapping
//! thread. The global BA always runs on its own thread (`loop_closing::global`); when its result
//! is written back differs: on the lagged schedule at a fixed point (when
//! [`GLOBAL_BA_JOIN_KEYFRAMES`] more keyframes are completed, or at the end), so that a run
//! repeats exactly; on the free thread as soon as it is done.

use geometry::sim3::Sim3;
use loop_closing::{
    DetectedLoop, GLOBAL_BA_ITERATIONS, GlobalBa, GlobalBaReport, LoopConfig, LoopCorrection, LoopCorrector,
    LoopDetector, OpenSeam, RefusedLoop, SEAM_BA_ITERATIONS, SeamCrossing, SeamWatch, loop_crossing,
};
use map::{KeyFrameId, MapIndex, SharedMap};
use mapping::{LocalMapper, MapperCamera, MappingInFlight, MappingReport};

/// On the lagged schedule, the global BA after a loop is written back when this many more
/// keyframes have been mapped (it runs meanwhile; ORB-SLAM2's takes about this long at KITTI rates).
pub const GLOBAL_BA_JOIN_KEYFRAMES: usize = 10;

/// What was done for one keyframe.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct KeyframeReport {
    /// The keyframe.
    pub keyframe: KeyFrameId,
    /// Local mapping of it (`None` when mapping is off).
    pub mapping: Option<MappingReport>,
    /// The loop it closes, when loop detection found one.
    pub loop_closure: Option<DetectedLoop>,
    /// Loop candidates that held on it but that its covisible keyframes did not confirm.
    pub refused_loops: Vec<RefusedLoop>,
    /// What the loop correction did, when it ran.
    pub loop_correction: Option<LoopCorrection>,
    /// When the corrected loop joined two maps of the atlas: `(merged map, map it joined)`.
    pub merged_maps: Option<(MapIndex, MapIndex)>,
    /// The seam of an earlier merge that the route passed over with this keyframe, or whose two
    /// sides its loop joined: a global BA started after its mapping to close it.
    pub seam: Option<SeamCrossing>,
    /// A global BA (started by an earlier loop or seam crossing) written back after this keyframe.
    pub global_ba: Option<GlobalBaReport>,
}

/// What the worker does.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct WorkerConfig {
    /// Detect loops (needs the keyframes' bag-of-words vectors, that is a vocabulary).
    pub(crate) detect_loops: bool,
    /// Correct the detected loops.
    pub(crate) correct_loops: bool,
    /// Have the new keyframe's neighbours confirm a loop (else ORB-SLAM2's check alone).
    pub(crate) confirm_loops: bool,
    /// Start a global BA after each correction.
    pub(crate) global_ba: bool,
    /// Write a finished global BA back at once (free mapping thread) rather than at the fixed point.
    pub(crate) join_when_done: bool,
}

/// A keyframe between [`KeyframeWorker::begin`] and [`KeyframeWorker::complete`].
#[derive(Debug)]
pub(crate) struct KeyframeInFlight {
    keyframe: KeyFrameId,
    mapping: Option<MappingInFlight>,
}

/// Local mapping and loop closing state, carried from keyframe to keyframe.
pub(crate) struct KeyframeWorker {
    config: WorkerConfig,
    camera: MapperCamera,
    mapper: Option<LocalMapper>,
    detector: LoopDetector,
    corrector: LoopCorrector,
    /// The running global BA and the count of keyframes mapped when it started.
    global_ba: Option<(GlobalBa, usize)>,
    /// Merges whose seam the route has not passed over yet.
    open_seams: Vec<SeamWatch>,
    processed: usize,
}

impl KeyframeWorker {
    pub(crate) fn new(config: WorkerConfig, camera: MapperCamera, mapper: Option<LocalMapper>) -> Self {
        Self {
            detector: LoopDetector::new(
                LoopConfig {
                    fix_scale: !camera.monocular,
                    neighbours_to_confirm: if config.confirm_loops {
                        LoopConfig::default().neighbours_to_confirm
                    } else {
                        0
                    },
                    ..LoopConfig::default()
                },
                camera.camera,
                camera.scales.clone(),
            ),
            corrector: LoopCorrector::new(camera.camera, camera.scales.clone(), !camera.monocular),
            config,
            camera,
            mapper,
            global_ba: None,
            open_seams: Vec::new(),
            processed: 0,
        }
    }

    /// Maps `keyframe`, looks for a loop it closes and corrects it, and writes back a global BA
    /// that is due: [`Self::begin`], then [`Self::complete`]. Each step takes the map's lock only
    /// for as long as it needs it.
    pub(crate) fn process(&mut self, map: &SharedMap, keyframe: KeyFrameId) -> KeyframeReport {
        let in_flight = self.begin(map, keyframe, false);
        self.complete(map, in_flight)
    }

    /// The first half of [`Self::process`]: local mapping's edits, its local BA started on a
    /// thread of its own, or, with `hurry`, new points only ([`LocalMapper::begin`]).
    pub(crate) fn begin(&mut self, map: &SharedMap, keyframe: KeyFrameId, hurry: bool) -> KeyframeInFlight {
        KeyframeInFlight { keyframe, mapping: self.mapper.as_mut().map(|m| m.begin(map, keyframe, hurry)) }
    }

    /// The second half of [`Self::process`]: the local BA written back and keyframes culled
    /// ([`LocalMapper::complete`]), a global BA that is due written back, then loop detection and
    /// correction.
    pub(crate) fn complete(&mut self, map: &SharedMap, in_flight: KeyframeInFlight) -> KeyframeReport {
        let KeyframeInFlight { keyframe, mapping } = in_flight;
        let mut report = KeyframeReport { keyframe, ..KeyframeReport::default() };
        report.mapping = match (self.mapper.as_mut(), mapping) {
            (Some(mapper), Some(mapping)) => Some(mapper.complete(map, mapping)),
            _ => None,
        };
        self.processed += 1;
        let due = self.global_ba.as_ref().is_some_and(|(ba, started)| {
            if self.config.join_when_done {
                ba.is_finished()
            } else {
                self.processed >= started + GLOBAL_BA_JOIN_KEYFRAMES
            }
        });
        if due {
            report.global_ba = self.finish(map);
        }
        report.seam = self.crossed_seam(map, keyframe);
        if !self.config.detect_loops {
            return report;
        }
        let search = self.detector.detect(&map.read(), keyframe);
        (report.loop_closure, report.refused_loops) = (search.found, search.refused);
        if self.config.correct_loops
            && let Some(found) = &report.loop_closure
        {
            // A newer loop makes a running global BA stale (ORB-SLAM2 aborts it too).
            if let Some((ba, _)) = self.global_ba.take() {
                ba.cancel();
            }
            // The essential graph is optimized without the map, so that tracking goes on
            // meanwhile (ORB-SLAM2 too holds its map lock only to edit).
            let maps = {
                let m = map.read();
                (m.map_of(found.current), m.map_of(found.matched))
            };
            let merging = match maps {
                (Some(current), Some(matched)) if current != matched => Some((current, matched)),
                _ => None,
            };
            // A loop that joins the two sides of a merge's seam crosses it.
            if merging.is_none()
                && let Some((crossing, correction)) = self.loop_crosses_seam(map, found)
            {
                (report.seam, report.loop_correction) = (Some(crossing), Some(correction));
                return report;
            }
            let mut found = found.clone();
            if let Some((current, _)) = merging {
                // The current keyframe's whole map first moves to where the loop puts the
                // current keyframe (ORB-SLAM3's merge; a similarity for a monocular map, whose
                // scale is its own), so that the correction below starts from it:
                // `world_matched_from_world_current`. The current keyframe is then where the
                // loop puts it.
                let mut m = map.write();
                if let Some(pose) = m.keyframe_pose(found.current) {
                    let new_from_old =
                        found.corrected_camera_from_world.inverse().compose(&Sim3::from_se3(&pose));
                    m.move_map(current, &new_from_old);
                }
                if let Some(pose) = m.keyframe_pose(found.current) {
                    found.corrected_camera_from_world = Sim3::from_se3(&pose);
                }
            }
            let mut pending = self.corrector.prepare(&mut map.write(), &found);
            pending.optimize();
            let mut map_now = map.write();
            report.loop_correction = Some(pending.apply(&mut map_now));
            // A loop between two maps of the atlas merges them.
            if let Some((current, matched)) = merging {
                map_now.merge(current, matched, found.current);
                report.merged_maps = Some((current, matched));
                let seam = OpenSeam { merged: current, into: matched, at: found.current };
                self.open_seams.push(SeamWatch::new(seam));
            }
            drop(map_now);
            self.start_global_ba(map, keyframe, GLOBAL_BA_ITERATIONS);
        }
        report
    }

    /// Whether the route has passed over an open seam with `keyframe`, just mapped; if so the
    /// seam is closed by a global BA started now ([`Self::close_seam`]).
    fn crossed_seam(&mut self, map: &SharedMap, keyframe: KeyFrameId) -> Option<SeamCrossing> {
        if !self.config.correct_loops {
            return None;
        }
        let crossing = {
            let m = map.read();
            self.open_seams.iter_mut().find_map(|s| s.passed(&m, keyframe))?
        };
        self.close_seam(map, keyframe, &crossing);
        Some(crossing)
    }

    /// Whether loop `found` joins the two sides of an open seam ([`loop_crossing`]); if so it is
    /// the seam's crossing: the side it matched, tied to the other only at the merge place, is
    /// the one corrected (the loop seen from there, [`DetectedLoop::reversed`], through
    /// [`LoopCorrector::prepare_crossing`]), and a global BA of at most [`SEAM_BA_ITERATIONS`]
    /// started now closes the seam, as [`Self::crossed_seam`] does.
    fn loop_crosses_seam(
        &mut self,
        map: &SharedMap,
        found: &DetectedLoop,
    ) -> Option<(SeamCrossing, LoopCorrection)> {
        let (crossing, reversed) = {
            let m = map.read();
            let crossing = self.open_seams.iter().find_map(|w| loop_crossing(&m, &w.seam, found))?;
            (crossing, found.reversed(&m)?)
        };
        let mut pending = self.corrector.prepare_crossing(&mut map.write(), &reversed);
        pending.optimize();
        let correction = pending.apply(&mut map.write());
        self.close_seam(map, found.current, &crossing);
        Some((crossing, correction))
    }

    /// Stops watching the seam `crossing` crossed and starts the global BA that closes it from
    /// `keyframe` (it replaces a running one, whose map lacked the crossing).
    fn close_seam(&mut self, map: &SharedMap, keyframe: KeyFrameId, crossing: &SeamCrossing) {
        self.open_seams.retain(|w| w.seam != crossing.seam);
        if let Some((ba, _)) = self.global_ba.take() {
            ba.cancel();
        }
        self.start_global_ba(map, keyframe, SEAM_BA_ITERATIONS);
    }

    /// Starts a global BA of at most `iterations` from `keyframe`'s correction, when configured.
    fn start_global_ba(&mut self, map: &SharedMap, keyframe: KeyFrameId, iterations: usize) {
        if self.config.global_ba {
            let camera = &self.camera;
            self.global_ba =
                GlobalBa::start(&map.read(), keyframe, camera.camera, camera.bf, &camera.scales, iterations)
                    .map(|ba| (ba, self.processed));
        }
    }

    /// Abandons a running global BA (it stops at its next iteration); returns `None` for the
    /// report it does not make.
    pub(crate) fn cancel(&mut self) -> Option<GlobalBaReport> {
        if let Some((ba, _)) = self.global_ba.take() {
            ba.cancel();
        }
        None
    }

    /// Waits for a running global BA (without the map) and writes it back.
    pub(crate) fn finish(&mut self, map: &SharedMap) -> Option<GlobalBaReport> {
        let (ba, _) = self.global_ba.take()?;
        let optimized = ba.join()?;
        Some(optimized.apply(&mut map.write()))
    }
}
