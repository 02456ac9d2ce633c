//! What tracking knows of local mapping when mapping runs on a free thread beside it.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

/// Local mapping's state as tracking sees it — ORB-SLAM2's `AcceptKeyFrames`,
/// `KeyframesInQueue` and `InterruptBA` — shared by the tracker (which queues keyframes) and the
/// mapping thread (which takes them when it can). Clones are handles to one state.
///
/// Without one, [`crate::tracker::Tracker`] takes local mapping to be always idle when a frame
/// is tracked, so a keyframe is never held back and nothing in its decisions depends on timing
/// (lock-step, or the facade's lagged schedule).
#[derive(Clone, Debug, Default)]
pub struct MappingStatus(Arc<Inner>);

#[derive(Debug, Default)]
struct Inner {
    /// Keyframes queued and not yet taken.
    waiting: Arc<AtomicUsize>,
    /// Whether a keyframe is being mapped.
    busy: AtomicBool,
    /// ORB-SLAM2's `mbAbortBA`: set by tracking when it wants a keyframe while mapping is busy,
    /// cleared when mapping takes the next one.
    interrupt: Arc<AtomicBool>,
}

impl MappingStatus {
    /// An idle mapping with nothing queued.
    pub fn new() -> Self {
        Self::default()
    }

    /// A keyframe was queued for mapping (the tracker's side).
    pub fn queued(&self) {
        self.0.waiting.fetch_add(1, Ordering::SeqCst);
    }

    /// Mapping took a queued keyframe (the mapping thread's side): busy, and no interrupt.
    pub fn started(&self) {
        self.0.busy.store(true, Ordering::SeqCst);
        self.0.interrupt.store(false, Ordering::SeqCst);
        let _ = self.0.waiting.fetch_update(Ordering::SeqCst, Ordering::SeqCst, |w| w.checked_sub(1));
    }

    /// Mapping finished the keyframe it took.
    pub fn finished(&self) {
        self.0.busy.store(false, Ordering::SeqCst);
    }

    /// Whether mapping would take a keyframe at once (ORB-SLAM2's `AcceptKeyFrames`): nothing
    /// being mapped, nothing waiting.
    pub fn idle(&self) -> bool {
        !self.0.busy.load(Ordering::SeqCst) && self.waiting() == 0
    }

    /// Keyframes queued and not yet taken (ORB-SLAM2's `KeyframesInQueue`).
    pub fn waiting(&self) -> usize {
        self.0.waiting.load(Ordering::SeqCst)
    }

    /// Asks the running local bundle adjustment to stop early (ORB-SLAM2's `InterruptBA`).
    pub fn interrupt(&self) {
        self.0.interrupt.store(true, Ordering::SeqCst);
    }

    /// The count [`MappingStatus::waiting`] reads, for the local mapper's check for keyframes
    /// that came in meanwhile (`mapping::LocalMapper::with_queue`).
    pub fn waiting_counter(&self) -> Arc<AtomicUsize> {
        Arc::clone(&self.0.waiting)
    }

    /// The flag [`MappingStatus::interrupt`] raises, for the local mapper's abort check.
    pub fn interrupt_flag(&self) -> Arc<AtomicBool> {
        Arc::clone(&self.0.interrupt)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_what_waits_and_clears_the_interrupt_when_mapping_takes_a_keyframe() {
        let status = MappingStatus::new();
        assert!(status.idle());
        status.queued();
        status.queued();
        assert!(!status.idle());
        assert_eq!(status.waiting(), 2);
        status.started();
        assert_eq!(status.waiting(), 1);
        status.interrupt();
        assert!(status.interrupt_flag().load(Ordering::SeqCst));
        status.finished();
        assert!(!status.idle(), "one still waits");
        status.started();
        assert!(!status.interrupt_flag().load(Ordering::SeqCst));
        status.finished();
        assert!(status.idle());
        // Taking more than was queued does not wrap.
        status.started();
        assert_eq!(status.waiting(), 0);
    }
}
