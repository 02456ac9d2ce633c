//! [`MappingSchedule::Lagged`](super::MappingSchedule::Lagged): each keyframe mapped in two
//! halves at points that only the frame sequence decides, its local BA running beside the
//! tracking of the frames in between.
//!
//! The keyframe a frame makes is begun right after that frame ([`KeyframeWorker::begin`]): local
//! mapping's edits, then its local BA started on a thread of its own. It is completed
//! ([`KeyframeWorker::complete`]: the BA written back, keyframes culled, loops detected and
//! corrected) once `lag` more frames are tracked, before the next one. A keyframe made while a
//! local BA is in flight is mapped in a hurry — new points, no fusion, no BA of its own, as
//! ORB-SLAM2's mapping does when keyframes queue — and completed right after the one in flight,
//! so that no loop correction runs under a BA that would write over it. So every map edit
//! tracking can see happens between two frames, and which frame sees which edit is fixed by the
//! frames alone; the thread timing decides only how long tracking waits for a BA at its point.

use std::collections::VecDeque;

use loop_closing::GlobalBaReport;
use map::{KeyFrameId, SharedMap};
use vx_graph::{Profiler, Target};

use crate::keyframes::{KeyframeInFlight, KeyframeReport, KeyframeWorker};

/// The lagged schedule's state.
pub(crate) struct Lagged {
    worker: KeyframeWorker,
    lag: usize,
    /// Keyframes begun and not completed, in order: the first with its local BA, the others
    /// hurried.
    in_flight: VecDeque<KeyframeInFlight>,
    /// The count of tracked frames at which they are completed.
    due: usize,
    /// Frames handed to tracking so far.
    tracked: usize,
}

impl Lagged {
    /// Keyframes through `worker`, each local BA written back `lag` tracked frames after the
    /// frame that made its keyframe.
    pub(crate) fn new(worker: KeyframeWorker, lag: usize) -> Self {
        Self { worker, lag, in_flight: VecDeque::new(), due: 0, tracked: 0 }
    }

    /// Before frame `frame_no` is tracked: completes the keyframes in flight when their point
    /// has come, and counts the frame.
    pub(crate) fn before_frame(
        &mut self,
        shared: &SharedMap,
        profiler: &Profiler,
        frame_no: u64,
    ) -> Vec<KeyframeReport> {
        let reports =
            if self.tracked >= self.due { self.complete(shared, profiler, frame_no) } else { Vec::new() };
        self.tracked += 1;
        reports
    }

    /// Keyframe `kf`, made by frame `frame_no` (just tracked): begun, in a hurry when a local BA
    /// is in flight. Returns the reports of the keyframes completed now (this one, without a
    /// lag).
    pub(crate) fn add(
        &mut self,
        shared: &SharedMap,
        profiler: &Profiler,
        kf: KeyFrameId,
        frame_no: u64,
    ) -> Vec<KeyframeReport> {
        let hurry = !self.in_flight.is_empty();
        let start = profiler.now_ns();
        if !hurry {
            self.due = self.tracked + self.lag;
        }
        let begun = self.worker.begin(shared, kf, hurry);
        profiler.record_span("keyframes", "mapping-begin", Target::Cpu, frame_no, start, profiler.now_ns());
        self.in_flight.push_back(begun);
        if self.tracked >= self.due {
            return self.complete(shared, profiler, frame_no);
        }
        Vec::new()
    }

    /// Completes the keyframes in flight, in order, before or after frame `frame_no` (waiting
    /// for the local BA).
    fn complete(&mut self, shared: &SharedMap, profiler: &Profiler, frame_no: u64) -> Vec<KeyframeReport> {
        if self.in_flight.is_empty() {
            return Vec::new();
        }
        let start = profiler.now_ns();
        let reports = self.in_flight.drain(..).map(|k| self.worker.complete(shared, k)).collect();
        profiler.record_span(
            "keyframes",
            "mapping-complete",
            Target::Cpu,
            frame_no,
            start,
            profiler.now_ns(),
        );
        reports
    }

    /// After the last frame, frame `frame_no`: the keyframes in flight completed (their
    /// reports), and the worker's last global BA written back (abandoned when `stopped`).
    pub(crate) fn finish(
        mut self,
        shared: &SharedMap,
        profiler: &Profiler,
        frame_no: u64,
        stopped: bool,
    ) -> (Vec<KeyframeReport>, Option<GlobalBaReport>) {
        let late = self.complete(shared, profiler, frame_no);
        let global_ba = if stopped { self.worker.cancel() } else { self.worker.finish(shared) };
        (late, global_ba)
    }
}
