//! ORB-SLAM2's `LocalBundleAdjustment`: the new keyframe's covisible window optimized with the
//! keyframes that see its points held fixed, outlier observations dropped. The window is a copy
//! ([`Window`]), so the optimization needs no map: [`LocalBa`] runs it on a thread of its own
//! while the caller goes on, and its result is written back when the caller asks for it.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Instant;

use bundle_adjust::ba::{BaObservation, Problem, solve_rejecting_outliers};
use geometry::Pinhole;
use map::{KeyFrameId, Map, Window};

use crate::LocalMapper;

/// What the optimization of a window needs, owned so that it can move to another thread.
#[derive(Clone, Debug)]
pub(crate) struct BaSolver {
    camera: Pinhole,
    /// Stereo baseline times fx, pixel·metres.
    bf: f64,
    /// Iterations before and after removing outliers.
    iterations: (usize, usize),
    threads: usize,
    /// When one is raised, the optimization ends at its next iteration.
    aborts: Vec<Arc<AtomicBool>>,
}

impl BaSolver {
    /// Local BA's schedule on `window`; returns which observations are inliers.
    pub(crate) fn optimize(&self, window: &mut Window) -> Vec<bool> {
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
        let inliers = solve_rejecting_outliers(
            &mut problem,
            &self.camera,
            self.bf,
            self.iterations,
            self.threads,
            &abort,
        );
        window.poses = problem.poses;
        window.positions = problem.points;
        inliers
    }
}

/// A local BA running on its own thread (named `local-ba`) on a copy of a keyframe's window.
#[derive(Debug)]
pub struct LocalBa {
    state: State,
}

#[derive(Debug)]
enum State {
    Running(JoinHandle<Option<Optimized>>),
    /// Optimized on the caller's thread (no thread could be made).
    Done(Optimized),
}

/// An optimized window, which of its observations are inliers, and how long the optimization
/// took, milliseconds.
type Optimized = (Window, Vec<bool>, f64);

/// Optimizes `window` with `solver`, timed.
fn optimized(solver: &BaSolver, mut window: Window) -> Optimized {
    let start = Instant::now();
    let inliers = solver.optimize(&mut window);
    (window, inliers, start.elapsed().as_secs_f64() * 1e3)
}

impl LocalBa {
    /// Starts optimizing `window` with `solver` on a new thread (on this one when no thread
    /// can be made).
    pub(crate) fn start(solver: BaSolver, window: Window) -> Self {
        let (sender, receiver) = std::sync::mpsc::channel::<Window>();
        let thread_solver = solver.clone();
        let spawned = std::thread::Builder::new().name("local-ba".into()).spawn(move || {
            let window = receiver.recv().ok()?;
            Some(optimized(&thread_solver, window))
        });
        let state = match spawned {
            Ok(handle) => match sender.send(window) {
                Ok(()) => State::Running(handle),
                Err(std::sync::mpsc::SendError(window)) => State::Done(optimized(&solver, window)),
            },
            Err(_) => State::Done(optimized(&solver, window)),
        };
        Self { state }
    }

    /// Whether the optimization is done (then writing it back does not wait).
    pub fn is_finished(&self) -> bool {
        match &self.state {
            State::Running(handle) => handle.is_finished(),
            State::Done(..) => true,
        }
    }

    /// Waits for the optimization: the optimized window, its inlier observations, and how long
    /// the optimization took, milliseconds; `None` when its thread panicked.
    pub(crate) fn join(self) -> Option<Optimized> {
        match self.state {
            State::Running(handle) => handle.join().ok().flatten(),
            State::Done(optimized) => Some(optimized),
        }
    }
}

impl LocalMapper {
    /// What optimizing a window takes from this mapper: its camera, schedule, threads and aborts.
    pub(crate) fn solver(&self) -> BaSolver {
        BaSolver {
            camera: self.camera.camera,
            bf: self.camera.bf,
            iterations: self.config.ba_iterations,
            threads: self.config.ba_threads,
            aborts: self.aborts.clone(),
        }
    }

    /// ORB-SLAM2's `LocalBundleAdjustment` on a map it may write at once. Returns free
    /// keyframes, points and dropped observations.
    pub(crate) fn local_ba(&self, map: &mut Map, keyframe: KeyFrameId) -> (usize, usize, usize) {
        let Some(mut window) = Window::local(map, keyframe, &self.camera.scales) else { return (0, 0, 0) };
        let inliers = self.solver().optimize(&mut window);
        Self::apply(map, &window, &inliers)
    }

    /// Writes a window back; returns its free keyframes, points and dropped observations.
    pub(crate) fn apply(map: &mut Map, window: &Window, inliers: &[bool]) -> (usize, usize, usize) {
        let applied = window.apply(map, inliers);
        (applied.keyframes, window.points.len(), applied.outliers)
    }
}
