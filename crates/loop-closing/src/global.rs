//! The global bundle adjustment ORB-SLAM2 runs after each loop correction
//! (`LoopClosing::RunGlobalBundleAdjustment`), on its own thread.
//!
//! [`GlobalBa::start`] copies the whole map into a [`map::Window`] (the caller holds the map
//! only for that) and optimizes it on a thread named `global-ba`: Huber-robust Levenberg–Marquardt, at
//! most [`GLOBAL_BA_ITERATIONS`] iterations after a loop (ORB-SLAM2's 10) and
//! [`crate::seam::SEAM_BA_ITERATIONS`] after a seam is crossed, the first keyframe fixed. Tracking and local mapping go on meanwhile, adding
//! keyframes and points the copy does not have. [`GlobalBa::join`] waits for it, and
//! [`OptimizedMap::apply`] writes the result back as ORB-SLAM2 does: optimized keyframes take their new poses, keyframes made since follow
//! their spanning-tree parent's correction, optimized points take their new positions, and
//! points made since follow their reference keyframe's.
//!
//! A newer loop abandons a running global BA ([`GlobalBa::cancel`]): the thread stops at its
//! next iteration and its result is dropped.

use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Instant;

use bundle_adjust::ba::{BaObservation, Problem, solve_until};
use geometry::{Pinhole, Se3};
use map::{KeyFrameId, Map, Window};

/// Iterations of the global BA (ORB-SLAM2: 10).
pub const GLOBAL_BA_ITERATIONS: usize = 10;

/// What a global BA did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct GlobalBaReport {
    /// The keyframe whose loop (or seam crossing) started it.
    pub loop_keyframe: KeyFrameId,
    /// Keyframes and points of the optimized copy.
    pub keyframes: usize,
    /// Points of the optimized copy.
    pub points: usize,
    /// Keyframes made after the copy, moved with their spanning-tree parent.
    pub propagated_keyframes: usize,
    /// Points made after the copy, moved with their reference keyframe.
    pub propagated_points: usize,
    /// Cost Σ information·|r|² (px²) before and after.
    pub cost: (f64, f64),
    /// Wall time of the optimization on its thread, milliseconds.
    pub solve_ms: f64,
    /// Wall time of writing it back (the caller holds the map for this), milliseconds.
    pub apply_ms: f64,
}

/// A global BA running on its own thread.
#[derive(Debug)]
pub struct GlobalBa {
    loop_keyframe: KeyFrameId,
    stop: Arc<AtomicBool>,
    handle: JoinHandle<(Window, (f64, f64), f64)>,
}

impl GlobalBa {
    /// Copies `map` and starts optimizing the copy on a new thread, at most `iterations`
    /// Levenberg–Marquardt iterations (it stops sooner once converged). `camera` is the rectified
    /// left camera, `bf` the stereo baseline times fx (pixel·metres), `scales` the pyramid's
    /// level scales. `None` when the map has nothing to move, or when the thread cannot be made.
    pub fn start(
        map: &Map,
        loop_keyframe: KeyFrameId,
        camera: Pinhole,
        bf: f64,
        scales: &[f32],
        iterations: usize,
    ) -> Option<Self> {
        let mut window = Window::global(map, scales)?;
        let stop = Arc::new(AtomicBool::new(false));
        let flag = Arc::clone(&stop);
        let handle = std::thread::Builder::new()
            .name("global-ba".into())
            .spawn(move || {
                let start = Instant::now();
                let observations = window.observations.iter();
                let mut problem = Problem::new(
                    window.poses.clone(),
                    window.fixed.clone(),
                    window.positions.clone(),
                    observations
                        .map(|o| BaObservation::new(o.pose, o.point, o.uv, o.u_right, o.information))
                        .collect(),
                );
                // Every observation kept but those of points behind their camera (they have no
                // residual, and one of them would make the cost infinite, so that no step could
                // lower it), under the Huber cost of local BA. ORB-SLAM2's global BA after a loop
                // is plain least squares; here a few observations left far off by the
                // essential graph's correction (a cost ten times the usual before the BA) would
                // otherwise bend the whole map towards them.
                for i in 0..problem.observations.len() {
                    problem.active[i] = problem.chi2(&camera, bf, i).is_finite();
                }
                let stop = || flag.load(Ordering::Relaxed);
                // One thread, as ORB-SLAM2's: it runs beside tracking and local mapping.
                // Reported as the plain reprojection cost, whatever cost the solve lowers.
                let before = problem.cost(&camera, bf, false);
                solve_until(&mut problem, &camera, bf, iterations, true, 1, &stop);
                let after = problem.cost(&camera, bf, false);
                window.poses = problem.poses;
                window.positions = problem.points;
                (window, (before, after), start.elapsed().as_secs_f64() * 1e3)
            })
            .ok()?;
        Some(Self { loop_keyframe, stop, handle })
    }

    /// The keyframe whose loop started it.
    pub fn loop_keyframe(&self) -> KeyFrameId {
        self.loop_keyframe
    }

    /// Whether the optimization is done (then [`GlobalBa::join`] does not wait).
    pub fn is_finished(&self) -> bool {
        self.handle.is_finished()
    }

    /// Stops the optimization at its next iteration and drops it.
    pub fn cancel(self) {
        self.stop.store(true, Ordering::Relaxed);
        let _ = self.handle.join();
    }

    /// Waits for the optimization (the map need not be held for this). `None` when the thread
    /// panicked.
    pub fn join(self) -> Option<OptimizedMap> {
        let (window, cost, solve_ms) = self.handle.join().ok()?;
        Some(OptimizedMap { loop_keyframe: self.loop_keyframe, window, cost, solve_ms })
    }
}

/// A finished global BA, to be written into the map.
#[derive(Debug)]
pub struct OptimizedMap {
    loop_keyframe: KeyFrameId,
    window: Window,
    cost: (f64, f64),
    solve_ms: f64,
}

impl OptimizedMap {
    /// Writes the optimization into `map`, carrying it to the keyframes and points made since the
    /// copy (see the module documentation).
    pub fn apply(self, map: &mut Map) -> GlobalBaReport {
        let Self { loop_keyframe, window, cost, solve_ms } = self;
        let start = Instant::now();
        let mut report = GlobalBaReport {
            loop_keyframe,
            keyframes: window.keyframes.len(),
            points: window.points.len(),
            cost,
            solve_ms,
            ..GlobalBaReport::default()
        };
        // Each keyframe's pose before and after, for the keyframes and points that follow them.
        let mut moved: BTreeMap<KeyFrameId, (Se3, Se3)> = BTreeMap::new();
        for (&k, pose) in window.keyframes.iter().zip(&window.poses) {
            if let Some(before) = map.keyframe_pose(k) {
                moved.insert(k, (before, *pose));
            }
        }
        // Keyframes the copy lacks take their parent's correction, down the spanning tree from
        // its roots (`new = old · parent_oldᵀ · parent_new` in `camera_from_world` poses).
        let mut propagated = Vec::new();
        let mut queue: VecDeque<KeyFrameId> =
            map.keyframe_ids().filter(|&k| map.keyframe(k).is_some_and(|kf| kf.parent().is_none())).collect();
        while let Some(k) = queue.pop_front() {
            let Some(kf) = map.keyframe(k) else { continue };
            let parent_motion = moved.get(&k).map(|(before, after)| before.inverse() * after);
            for &child in kf.children() {
                if !moved.contains_key(&child)
                    && let (Some(motion), Some(before)) = (parent_motion, map.keyframe_pose(child))
                {
                    let mut after = before * motion;
                    after.rotation.renormalize();
                    moved.insert(child, (before, after));
                    propagated.push((child, after));
                }
                queue.push_back(child);
            }
        }
        window.apply(map, &[]);
        for (k, after) in propagated {
            if let Some(kf) = map.keyframe_mut(k) {
                kf.camera_from_world = after;
                report.propagated_keyframes += 1;
            }
        }
        // Points the copy lacks follow their reference keyframe.
        let optimized: BTreeSet<_> = window.points.iter().copied().collect();
        let followers: Vec<_> = map
            .point_ids()
            .filter(|p| !optimized.contains(p))
            .filter_map(|p| {
                let mp = map.point(p)?;
                let (before, after) = moved.get(&mp.reference)?;
                Some((p, after.inverse() * (before * mp.position)))
            })
            .collect();
        for (p, position) in followers {
            if map.set_position(p, position).is_ok() {
                report.propagated_points += 1;
            }
        }
        report.apply_ms = start.elapsed().as_secs_f64() * 1e3;
        report
    }
}

#[cfg(test)]
mod tests {
    use geometry::nalgebra::{Point3, Vector3, Vector6};
    use geometry::{SplitMix64, se3_exp};
    use map::{Feature, KeyFrame, MapPointId};

    use super::*;
    use crate::test_support::{BF, CAMERA, truth};

    /// What a test keyframe sees: an existing map point or where to put a new one, and the point's
    /// true position.
    type Sighting = (Result<MapPointId, Point3<f64>>, Point3<f64>);

    /// Adds a keyframe at `pose`, from true pose `i`, that observes the true `points` exactly in
    /// stereo: existing map points by id, or new ones (reference: this keyframe) placed at the
    /// given position.
    fn add_keyframe(
        map: &mut Map,
        i: usize,
        pose: Se3,
        points: &[Sighting],
    ) -> (KeyFrameId, Vec<MapPointId>) {
        let features: Vec<Feature> = points
            .iter()
            .map(|(_, p)| {
                let c = truth(i) * p;
                let uv = CAMERA.project(&c).expect("in front");
                Feature {
                    x: uv.x as f32,
                    y: uv.y as f32,
                    octave: 0,
                    angle_deg: 0.0,
                    stereo: Some(((uv.x - BF / c.z) as f32, c.z as f32)),
                }
            })
            .collect();
        let n = features.len();
        let k = map.add_keyframe(KeyFrame::new(i, i as f64, pose, features, vec![[0; 32]; n]));
        let mut ids = Vec::new();
        for (index, (point, _)) in points.iter().enumerate() {
            let p = match point {
                Ok(p) => *p,
                Err(at) => map.add_point(*at, [0; 32], k).expect("point"),
            };
            map.add_observation(p, k, index).expect("observation");
            ids.push(p);
        }
        map.update_connections(k).expect("connections");
        (k, ids)
    }

    /// Six keyframes off their true poses, points off theirs; a seventh keyframe and its new
    /// points arrive while the global BA runs, placed relative to the sixth's wrong pose as
    /// tracking would. Afterwards all of them are where the measurements say.
    #[test]
    fn corrects_the_map_and_what_was_made_meanwhile() {
        let mut rng = SplitMix64::new(7);
        let mut uniform = move |lo: f64, hi: f64| lo + (hi - lo) * rng.next_unit();
        let truths: Vec<Point3<f64>> = (0..220)
            .map(|_| Point3::new(uniform(-6.0, 9.0), uniform(-2.0, 2.0), uniform(8.0, 30.0)))
            .collect();
        let mut map = Map::new();
        let mut ids: Vec<MapPointId> = Vec::new();
        let mut poses = Vec::new();
        // Keyframe i sees points 20i..20i+100, so its spanning-tree parent is keyframe i − 1.
        for i in 0..6 {
            let twist = Vector6::from_fn(|_, _| uniform(-0.01, 0.01));
            let pose = if i == 0 { truth(0) } else { se3_exp(&twist) * truth(i) };
            poses.push(pose);
            let seen: Vec<_> = (20 * i..20 * i + 100)
                .map(|j| {
                    let off = Vector3::from_fn(|_, _| uniform(-0.3, 0.3));
                    (ids.get(j).copied().ok_or(truths[j] + off), truths[j])
                })
                .collect();
            let (_, observed) = add_keyframe(&mut map, i, pose, &seen);
            ids.extend_from_slice(&observed[ids.len() - 20 * i..]);
        }
        let running =
            GlobalBa::start(&map, 5, CAMERA, BF, &[1.0], GLOBAL_BA_ITERATIONS).expect("something moves");
        // Keyframe 6, tracked against keyframe 5's wrong pose, sees 80 old points and makes 20.
        let pose6 = truth(6) * truth(5).inverse() * poses[5];
        let seen: Vec<_> = (120..220)
            .map(|j| (ids.get(j).copied().ok_or(pose6.inverse() * (truth(6) * truths[j])), truths[j]))
            .collect();
        let (k6, observed) = add_keyframe(&mut map, 6, pose6, &seen);
        ids.extend_from_slice(&observed[80..]);
        assert_eq!(map.keyframe(k6).and_then(|k| k.parent()), Some(5));
        let report = running.join().expect("finished").apply(&mut map);
        assert_eq!((report.keyframes, report.points), (6, 200));
        assert_eq!((report.propagated_keyframes, report.propagated_points), (1, 20));
        assert!(report.cost.1 < 1e-6 * report.cost.0, "cost {:?}", report.cost);
        for (k, i) in map.keyframe_ids().zip(0..) {
            let error = map.keyframe_pose(k).expect("pose") * truth(i).inverse();
            assert!(error.translation.vector.norm() < 1e-4, "keyframe {i} off by {error}");
            assert!(error.rotation.angle() < 1e-5, "keyframe {i} off by {error}");
        }
        // Every point lands on its keypoints (left and right) in every keyframe that sees it; in
        // metres far points stay less certain (2 m a pixel of disparity at 29 m).
        for &p in &ids {
            let mp = map.point(p).expect("point");
            for (&k, &index) in mp.observations() {
                let kf = map.keyframe(k).expect("keyframe");
                let c = kf.camera_from_world * mp.position;
                let uv = CAMERA.project(&c).expect("in front");
                let f = &kf.features[index];
                let right = f.stereo.expect("stereo").0;
                let error = (uv.x - f64::from(f.x))
                    .abs()
                    .max((uv.y - f64::from(f.y)).abs())
                    .max((uv.x - BF / c.z - f64::from(right)).abs());
                assert!(error < 0.05, "point {p} in keyframe {k}: {error} px off");
            }
        }
    }
}
