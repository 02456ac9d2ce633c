//! Frames as a camera delivers them: every frame in order as fast as the system takes them, or
//! at the camera rate, where a frame that arrives while the system is busy is dropped when a
//! newer one is there, or the frames an earlier paced run kept (the others dropped), so that
//! such a run replays exactly.

use std::collections::BTreeSet;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, OnceLock};
use std::time::{Duration, Instant};

/// Whether a stop flag ([`SystemConfig::stop`](super::SystemConfig::stop)) is there and up.
pub(super) fn raised(flag: Option<&Arc<AtomicBool>>) -> bool {
    flag.is_some_and(|f| f.load(Ordering::Relaxed))
}

/// Frames as a camera delivers them: every one in order, or in real time with drops.
pub(super) struct Camera {
    frames: dataset_io::Prefetch,
    /// Ends the stream when raised.
    stop: Option<Arc<AtomicBool>>,
    /// Frames in the run.
    count: usize,
    next: usize,
    rate_hz: Option<f64>,
    /// Only these frames are delivered, as fast as taken; the others are dropped.
    kept: Option<Arc<BTreeSet<usize>>>,
    /// When the first frame was in hand: the stream starts then, once the system is set up (a
    /// GPU context and its pipelines can take longer than a frame period to create). Shared
    /// with the run, which times its frames from then.
    start: Arc<OnceLock<Instant>>,
}

impl Camera {
    /// The first `count` frames of `frames`, at `rate_hz` when set, or only those in `kept`,
    /// until `stop` goes up; the stream's start goes into `start` when the first frame is in
    /// hand.
    pub(super) fn new(
        frames: dataset_io::Prefetch,
        count: usize,
        pace: (Option<f64>, Option<Arc<BTreeSet<usize>>>),
        stop: Option<Arc<AtomicBool>>,
        start: Arc<OnceLock<Instant>>,
    ) -> Self {
        let (rate_hz, kept) = pace;
        Self { frames, stop, count, next: 0, rate_hz, kept, start }
    }

    /// The next frame to process (its position in the sequence and its decoded images) and the
    /// positions dropped before it.
    pub(super) fn next(
        &mut self,
    ) -> Option<(usize, Result<dataset_io::Frame, dataset_io::Error>, Vec<usize>)> {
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
            if let Some(kept) = &self.kept {
                if kept.contains(&index) {
                    return Some((index, frame, dropped));
                }
                dropped.push(index);
                continue;
            }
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
