//! The flags that choose when local mapping runs beside tracking (`slam run`, `slam bench paper`).

use slam::system::MappingSchedule;

/// When each keyframe's local mapping and loop closing run.
#[derive(clap::Args, Clone, Debug)]
pub(crate) struct ScheduleArgs {
    /// Frames tracked while a keyframe's local BA runs on its own thread, before its result is
    /// written back at that fixed point (0, the default: lock-step, each keyframe mapped before
    /// the next frame; 8 ran fastest on two cores). The trajectory is the same on every run,
    /// whatever the thread timing.
    #[arg(long, default_value_t = 0, conflicts_with = "mapping_thread")]
    mapping_lag: usize,
    /// Local mapping on ORB-SLAM2's free thread instead: it takes each keyframe as soon as it
    /// can, so the trajectory depends on thread timing.
    #[arg(long)]
    mapping_thread: bool,
}

impl ScheduleArgs {
    /// The schedule these flags choose.
    pub(crate) fn schedule(&self) -> MappingSchedule {
        if self.mapping_thread { MappingSchedule::Free } else { MappingSchedule::Lagged(self.mapping_lag) }
    }
}
