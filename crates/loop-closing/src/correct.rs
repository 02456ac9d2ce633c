//! Loop correction as ORB-SLAM2's `LoopClosing::CorrectLoop`, in Sim(3): the current keyframe and
//! its covisible neighbours move to where the loop's similarity puts them, their points with
//! them; the loop's matched points are fused into the current keyframe, and the points of the
//! loop keyframe's neighbourhood into every moved keyframe (`SearchAndFuse`); then the essential
//! graph — spanning tree, strong covisibility (≥ 100 shared points), earlier loop edges and the
//! new loop connections — is optimized as a Sim(3) graph with the loop keyframe fixed, and every
//! point follows the keyframe that corrected it (else its reference keyframe). Stereo and RGB-D
//! hold every scale at 1 (ORB-SLAM2's `bFixScale`); a monocular map's scale drift is corrected.
//! Keyframes keep rigid poses: a similarity `[sR | t]` becomes `[R | t/s]`.
//!
//! The global bundle adjustment that ORB-SLAM2 runs afterwards is [`crate::global`].

use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::time::Instant;

use bundle_adjust::pose_graph::{Matrix7, PoseGraphOptions, Sim3Edge, Sim3Graph, optimize_sim3};
use geometry::sim3::Sim3;
use geometry::{Pinhole, Se3};
use map::{IdMap, KeyFrameId, Map, MapPointId};

use crate::detect::{DetectedLoop, project_and_match, search_points};

/// Covisibility weight from which an edge enters the essential graph (ORB-SLAM2: 100).
pub const ESSENTIAL_WEIGHT: usize = 100;

/// What a correction did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LoopCorrection {
    /// Keyframes moved directly by the loop (the current one and its neighbours).
    pub corrected_keyframes: usize,
    /// Matched points fused into the current keyframe.
    pub fused_points: usize,
    /// Points of the loop's neighbourhood fused into the moved keyframes (`SearchAndFuse`).
    pub neighbourhood_fused: usize,
    /// Vertices and edges of the essential graph.
    pub graph_vertices: usize,
    /// Edges of the essential graph.
    pub graph_edges: usize,
    /// Essential-graph cost before and after.
    pub cost: (f64, f64),
    /// Wall time, milliseconds.
    pub ms: f64,
}

/// Keeps the loop edges between corrections (they enter every later essential graph).
#[derive(Clone, Debug)]
pub struct LoopCorrector {
    loop_edges: BTreeSet<(KeyFrameId, KeyFrameId)>,
    camera: Pinhole,
    /// Scale factor of each pyramid level.
    scales: Vec<f32>,
    fix_scale: bool,
}

/// Search radius of `SearchAndFuse`, pixels at level 0 (ORB-SLAM2: 4).
pub const FUSE_RADIUS_PX: f64 = 4.0;

fn centre_relative(a: &Se3, b: &Se3) -> Se3 {
    // `a_from_b` for two `camera_from_world` poses.
    a * b.inverse()
}

impl LoopCorrector {
    /// A corrector with no loop edges yet, projecting with `camera` (the rectified left camera)
    /// and the pyramid's `scales`; `fix_scale` holds every keyframe's scale (stereo, RGB-D).
    pub fn new(camera: Pinhole, scales: Vec<f32>, fix_scale: bool) -> Self {
        Self { loop_edges: BTreeSet::new(), camera, scales, fix_scale }
    }

    /// Corrects `map` for a detected loop (see the module documentation): [`Self::prepare`],
    /// [`PendingCorrection::optimize`] and [`PendingCorrection::apply`] in a row.
    pub fn correct(&mut self, map: &mut Map, found: &DetectedLoop) -> LoopCorrection {
        let mut pending = self.prepare(map, found);
        pending.optimize();
        pending.apply(map)
    }

    /// ORB-SLAM2's `SearchAndFuse`: the points of `matched`'s neighbourhood, projected into each
    /// keyframe of `group` at its pose, replace the points they land on and become observations
    /// where there are none. Returns how many did.
    fn search_and_fuse(&self, map: &mut Map, matched: KeyFrameId, group: &[KeyFrameId]) -> usize {
        let mut region: Vec<KeyFrameId> = map.covisible(matched, usize::MAX);
        region.push(matched);
        let loop_points: BTreeSet<MapPointId> = region
            .iter()
            .filter_map(|&k| map.keyframe(k))
            .flat_map(|kf| kf.points().map(|(_, p)| p))
            .collect();
        let loop_points = search_points(map, loop_points.into_iter(), &self.scales);
        let mut fused_count = 0;
        for &k in group {
            let Some(kf) = map.keyframe(k) else { continue };
            let own: BTreeSet<MapPointId> = kf.points().map(|(_, p)| p).collect();
            let mut taken = vec![false; kf.features.len()];
            let pose = kf.camera_from_world;
            let matches = project_and_match(
                map,
                kf,
                &pose,
                loop_points.iter().filter(|sp| !own.contains(&sp.id)),
                &self.camera,
                &self.scales,
                FUSE_RADIUS_PX,
                &mut taken,
                &mut 0,
            );
            for (i, loop_point) in matches {
                if map.point(loop_point).is_none() {
                    continue;
                }
                let fused = match map.keyframe(k).and_then(|kf| kf.point(i)) {
                    Some(existing) if existing != loop_point => {
                        map.replace_point(existing, loop_point).is_ok()
                    }
                    Some(_) => false,
                    None => map.add_observation(loop_point, k, i).is_ok(),
                };
                fused_count += usize::from(fused);
            }
        }
        fused_count
    }

    /// The correction's edits up to the essential graph (steps 1–3 of the module documentation:
    /// the current keyframe's group moved, the loop's points fused, the new connections), and
    /// the graph itself, to be optimized without the map ([`PendingCorrection::optimize`]) and
    /// written back ([`PendingCorrection::apply`]). Nothing is done when the current keyframe
    /// is gone.
    pub fn prepare(&mut self, map: &mut Map, found: &DetectedLoop) -> PendingCorrection {
        self.prepare_with(map, found, true)
    }

    /// [`Self::prepare`] for a loop that crosses a merge's seam, seen from its side to move
    /// ([`DetectedLoop::reversed`]): the same steps without `SearchAndFuse` (step 2b), which
    /// fuses the moved side's points with the other's before the essential graph and the global
    /// BA have bent the rest of the moved side to them (docs/RELIABILITY.md has the measured
    /// effect).
    pub fn prepare_crossing(&mut self, map: &mut Map, found: &DetectedLoop) -> PendingCorrection {
        self.prepare_with(map, found, false)
    }

    fn prepare_with(
        &mut self,
        map: &mut Map,
        found: &DetectedLoop,
        fuse_neighbourhood: bool,
    ) -> PendingCorrection {
        let start = Instant::now();
        let mut report = LoopCorrection::default();
        let current = found.current;
        let Some(current_pose) = map.keyframe(current).map(|k| k.camera_from_world) else {
            return PendingCorrection {
                report,
                start,
                ids: Vec::new(),
                before_graph: Vec::new(),
                graph: Sim3Graph { poses: Vec::new(), fixed: Vec::new(), edges: Vec::new(), fix_scale: true },
                moved: BTreeMap::new(),
            };
        };
        // 1. The current keyframe's group moves rigidly with it.
        let mut group: Vec<KeyFrameId> = map.covisible(current, usize::MAX);
        group.push(current);
        let before: BTreeMap<KeyFrameId, Se3> =
            map.keyframe_ids().filter_map(|k| map.keyframe(k).map(|kf| (k, kf.camera_from_world))).collect();
        // S_iw' = S_ic · S_cw', the group's corrected similarities `camera_from_world`.
        let mut corrected: BTreeMap<KeyFrameId, Sim3> = BTreeMap::new();
        for &k in &group {
            if let Some(&pose) = before.get(&k) {
                let mut s = Sim3::from_se3(&centre_relative(&pose, &current_pose))
                    .compose(&found.corrected_camera_from_world);
                s.rotation.renormalize();
                corrected.insert(k, s);
            }
        }
        // Each moved point, with the keyframe that moved it (ORB-SLAM2's `mnCorrectedReference`).
        let mut moved: BTreeMap<MapPointId, KeyFrameId> = BTreeMap::new();
        for &k in &group {
            let (Some(&old), Some(new)) = (before.get(&k), corrected.get(&k)) else { continue };
            let points: Vec<MapPointId> =
                map.keyframe(k).map(|kf| kf.points().map(|(_, p)| p).collect()).unwrap_or_default();
            let world_from_new = new.inverse();
            for p in points {
                if !moved.contains_key(&p)
                    && let Some(mp) = map.point(p)
                {
                    moved.insert(p, k);
                    let position = world_from_new.transform_point(&(old * mp.position));
                    let _ = map.set_position(p, position);
                }
            }
        }
        for (&k, s) in &corrected {
            if let Some(kf) = map.keyframe_mut(k) {
                kf.camera_from_world = s.to_se3();
            }
        }
        report.corrected_keyframes = corrected.len();
        // 2. The loop's points replace the current keyframe's duplicates of them.
        report.fused_points = fuse_loop_matches(map, found);
        // 2b. SearchAndFuse: the loop keyframe's neighbourhood, projected into each moved
        // keyframe, replaces the points it lands on and adds observations where there are none.
        if fuse_neighbourhood {
            report.neighbourhood_fused = self.search_and_fuse(map, found.matched, &group);
        }
        // 3. New connections made by the loop (the group's links to outside it).
        let group_set: BTreeSet<KeyFrameId> = group.iter().copied().collect();
        let mut loop_connections: BTreeSet<(KeyFrameId, KeyFrameId)> = BTreeSet::new();
        for &k in &group {
            let previous: BTreeSet<KeyFrameId> =
                map.keyframe(k).map(|kf| kf.connected().collect()).unwrap_or_default();
            let _ = map.update_connections(k);
            if let Some(kf) = map.keyframe(k) {
                for other in kf.connected() {
                    if !previous.contains(&other) && !group_set.contains(&other) {
                        loop_connections.insert((k.min(other), k.max(other)));
                    }
                }
            }
        }
        self.loop_edges.insert((found.matched.min(current), found.matched.max(current)));
        // 4. The essential graph.
        let ids: Vec<KeyFrameId> = map.keyframe_ids().collect();
        let index: BTreeMap<KeyFrameId, usize> = ids.iter().enumerate().map(|(i, k)| (*k, i)).collect();
        // Each keyframe's similarity `camera_from_world` before the optimization: the group's
        // corrected ones, the others' poses.
        let before_graph: Vec<Sim3> = ids
            .iter()
            .map(|k| match corrected.get(k) {
                Some(s) => *s,
                None => Sim3::from_se3(&map.keyframe(*k).map_or(Se3::identity(), |kf| kf.camera_from_world)),
            })
            .collect();
        // Vertex poses `world_from_camera`, the group at its corrected place.
        let poses: Vec<Sim3> = before_graph.iter().map(Sim3::inverse).collect();
        // Measurements between keyframes from the poses before the loop (for the group) — the
        // relative motions tracking and mapping estimated — except across the loop itself,
        // where they come from the corrected poses.
        let unchanged = |k: KeyFrameId| -> Sim3 {
            Sim3::from_se3(&before.get(&k).copied().unwrap_or_else(Se3::identity).inverse())
        };
        let corrected_pose = |k: KeyFrameId| -> Sim3 { poses[index[&k]] };
        let mut pairs: BTreeMap<(KeyFrameId, KeyFrameId), bool> = BTreeMap::new(); // pair → across the loop
        for &(a, b) in &loop_connections {
            pairs.insert((a, b), true);
        }
        // The loop's own edge always measures the corrected poses, even when the current
        // keyframe's new connections did not list the loop keyframe.
        pairs.insert((found.matched.min(current), found.matched.max(current)), true);
        for &k in &ids {
            let Some(kf) = map.keyframe(k) else { continue };
            if let Some(parent) = kf.parent() {
                pairs.entry((parent.min(k), parent.max(k))).or_insert(false);
            }
            for other in kf.connected() {
                if kf.weight(other) >= ESSENTIAL_WEIGHT && index.contains_key(&other) {
                    pairs.entry((other.min(k), other.max(k))).or_insert(false);
                }
            }
        }
        for &(a, b) in &self.loop_edges {
            pairs.entry((a, b)).or_insert(false);
        }
        let edges: Vec<Sim3Edge> = pairs
            .iter()
            .filter(|((a, b), _)| index.contains_key(a) && index.contains_key(b) && a != b)
            .map(|(&(a, b), &across)| {
                let measurement = if across {
                    corrected_pose(a).inverse().compose(&corrected_pose(b))
                } else {
                    unchanged(a).inverse().compose(&unchanged(b))
                };
                Sim3Edge { from: index[&a], to: index[&b], measurement, information: Matrix7::identity() }
            })
            .collect();
        let fixed: Vec<bool> = ids.iter().map(|k| *k == found.matched).collect();
        let graph = Sim3Graph { poses, fixed, edges, fix_scale: self.fix_scale };
        report.graph_vertices = graph.poses.len();
        report.graph_edges = graph.edges.len();
        PendingCorrection { report, start, ids, before_graph, graph, moved }
    }
}

/// Step 2 of a correction: the loop's matched points replace the current keyframe's duplicates
/// of them, or become its observations where it had none. Returns how many did.
fn fuse_loop_matches(map: &mut Map, found: &DetectedLoop) -> usize {
    let mut fused = 0;
    for &(index, loop_point) in &found.matched_points {
        if map.point(loop_point).is_none() {
            continue;
        }
        let done = match map.keyframe(found.current).and_then(|kf| kf.point(index)) {
            Some(own) if own != loop_point => map.replace_point(own, loop_point).is_ok(),
            Some(_) => false,
            None => map.add_observation(loop_point, found.current, index).is_ok(),
        };
        fused += usize::from(done);
    }
    fused
}

/// A loop correction between its edits and its essential graph's result (see
/// [`LoopCorrector::prepare`]). Tracking may go on meanwhile: keyframes and points it adds before
/// [`Self::apply`] follow the correction of the keyframe they hang from.
#[derive(Clone, Debug)]
pub struct PendingCorrection {
    report: LoopCorrection,
    start: Instant,
    /// The graph's keyframes, in vertex order.
    ids: Vec<KeyFrameId>,
    /// Each vertex's similarity `camera_from_world` before the optimization.
    before_graph: Vec<Sim3>,
    graph: Sim3Graph,
    /// Points moved in step 1, with the keyframe that moved them.
    moved: BTreeMap<MapPointId, KeyFrameId>,
}

impl PendingCorrection {
    /// Optimizes the essential graph (step 4), 20 iterations; needs no map.
    pub fn optimize(&mut self) {
        if self.graph.poses.is_empty() {
            return;
        }
        let options = PoseGraphOptions { max_iterations: 20, ..PoseGraphOptions::default() };
        if let Ok(summary) = optimize_sim3(&mut self.graph, &options) {
            self.report.cost = (summary.initial_cost, summary.final_cost);
        }
    }

    /// Writes the optimized graph into `map` (step 5): keyframes take their optimized poses,
    /// rigid (`[R | t/s]`); each point follows the keyframe that corrected it in step 1, else
    /// its reference keyframe (or any that sees it): `S_wr(after) · S_rw(before) · p`. A keyframe
    /// added since [`LoopCorrector::prepare`] takes its spanning-tree parent's rigid motion
    /// (`new = old · parent_oldᵀ · parent_new`), and the points it made follow it.
    pub fn apply(self, map: &mut Map) -> LoopCorrection {
        let Self { mut report, start, ids, before_graph, graph, moved } = self;
        let index: IdMap<usize> = ids.iter().enumerate().map(|(i, k)| (*k, i)).collect();
        let mut motions: IdMap<(Se3, Se3)> = IdMap::default();
        for (k, world_from_camera) in ids.iter().zip(&graph.poses) {
            if let Some(kf) = map.keyframe(*k) {
                let mut after = world_from_camera.inverse().to_se3();
                after.rotation.renormalize();
                motions.insert(*k, (kf.camera_from_world, after));
            }
        }
        // Keyframes added meanwhile, down the spanning tree from the graph's keyframes.
        let mut queue: VecDeque<KeyFrameId> = ids.iter().copied().collect();
        while let Some(k) = queue.pop_front() {
            let Some(&(before, after)) = motions.get(&k) else { continue };
            let children: Vec<KeyFrameId> =
                map.keyframe(k).map(|kf| kf.children().iter().copied().collect()).unwrap_or_default();
            for child in children {
                if !motions.contains_key(&child)
                    && let Some(old) = map.keyframe_pose(child)
                {
                    let mut new = old * before.inverse() * after;
                    new.rotation.renormalize();
                    motions.insert(child, (old, new));
                    queue.push_back(child);
                }
            }
        }
        let points: Vec<MapPointId> = map.point_ids().collect();
        for p in points {
            let Some(mp) = map.point(p) else { continue };
            let reference = moved.get(&p).copied().or_else(|| {
                if mp.observations().contains_key(&mp.reference) {
                    Some(mp.reference)
                } else {
                    mp.observations().keys().next().copied()
                }
            });
            let Some(r) = reference else { continue };
            let position = match index.get(&r) {
                Some(&v) => graph.poses[v].transform_point(&before_graph[v].transform_point(&mp.position)),
                None => match motions.get(&r) {
                    Some((before, after)) => after.inverse() * (before * mp.position),
                    None => continue,
                },
            };
            let _ = map.set_position(p, position);
        }
        for (k, (_, after)) in motions.iter() {
            if let Some(kf) = map.keyframe_mut(*k) {
                kf.camera_from_world = *after;
            }
        }
        report.ms = start.elapsed().as_secs_f64() * 1e3;
        report
    }
}

#[cfg(test)]
mod tests {
    use geometry::SplitMix64;
    use geometry::nalgebra::{Point3, Translation3};
    use map::{Feature, KeyFrame};

    use super::*;
    use crate::test_support::{BF, CAMERA, truth};

    /// What a test keyframe sees: an existing map point or where to put a new one, and the
    /// point's descriptor.
    type Sighting = (Result<MapPointId, Point3<f64>>, [u8; 32]);

    /// Adds a keyframe at `pose` that sees `points` where `pose` puts them, in stereo.
    fn add_keyframe(map: &mut Map, i: usize, pose: Se3, points: &[Sighting]) -> Vec<MapPointId> {
        let position = |map: &Map, p: &Result<MapPointId, Point3<f64>>| match p {
            Ok(id) => map.point(*id).expect("point").position,
            Err(at) => *at,
        };
        let features: Vec<Feature> = points
            .iter()
            .map(|(p, _)| {
                let c = pose * position(map, p);
                let uv = CAMERA.project(&c).expect("in front");
                let right = (uv.x - BF / c.z) as f32;
                Feature {
                    x: uv.x as f32,
                    y: uv.y as f32,
                    octave: 0,
                    angle_deg: 0.0,
                    stereo: Some((right, c.z as f32)),
                }
            })
            .collect();
        let descriptors = points.iter().map(|(_, d)| *d).collect();
        let k = map.add_keyframe(KeyFrame::new(i, i as f64, pose, features, descriptors));
        let mut ids = Vec::new();
        for (index, (point, descriptor)) in points.iter().enumerate() {
            let p = match point {
                Ok(p) => *p,
                Err(at) => map.add_point(*at, *descriptor, k).expect("point"),
            };
            map.add_observation(p, k, index).expect("observation");
            ids.push(p);
        }
        map.update_connections(k).expect("connections");
        ids
    }

    /// Keyframe 7 drifted 0.4 m and closes a loop with keyframe 0; while the essential graph is
    /// optimized, tracking adds keyframe 8 (child of 7) with 20 new points. The correction
    /// moves the rest of the map exactly as without keyframe 8, and keyframe 8 and its points
    /// keep where they are relative to keyframe 7.
    #[test]
    fn what_tracking_adds_during_the_optimization_follows_its_parent() {
        let mut rng = SplitMix64::new(11);
        let mut uniform = move |lo: f64, hi: f64| lo + (hi - lo) * rng.next_unit();
        let truths: Vec<(Point3<f64>, [u8; 32])> = (0..220)
            .map(|_| {
                let p = Point3::new(uniform(-6.0, 9.0), uniform(-2.0, 2.0), uniform(8.0, 30.0));
                (p, std::array::from_fn(|_| (uniform(0.0, 256.0)) as u8))
            })
            .collect();
        // Keyframe i sees points 20i..20i+60 (its parent is keyframe i − 1), drifting from
        // keyframe 4 on.
        let drift = |i: usize| {
            Se3::from_parts(Translation3::new(0.1 * i.saturating_sub(3) as f64, 0.0, 0.0), Default::default())
        };
        let mut map = Map::new();
        let mut ids: Vec<MapPointId> = Vec::new();
        for i in 0..8 {
            let pose = truth(i) * drift(i);
            let seen: Vec<_> = (20 * i..20 * i + 60)
                .map(|j| (ids.get(j).copied().ok_or(drift(i).inverse() * truths[j].0), truths[j].1))
                .collect();
            let observed = add_keyframe(&mut map, i, pose, &seen);
            ids.extend_from_slice(&observed[ids.len() - 20 * i..]);
        }
        let found = DetectedLoop {
            current: 7,
            matched: 0,
            frames: (7, 0),
            current_from_matched: Sim3::from_se3(&(truth(7) * truth(0).inverse())),
            corrected_camera_from_world: Sim3::from_se3(&truth(7)),
            correction: 0.4,
            path_length: 3.5,
            inliers: 0,
            matches: 0,
            matched_points: Vec::new(),
        };
        let mut corrector = LoopCorrector::new(CAMERA, vec![1.0], true);
        let mut without = map.clone();
        let expected = corrector.clone().correct(&mut without, &found);

        let mut pending = corrector.prepare(&mut map, &found);
        let pose7 = map.keyframe_pose(7).expect("keyframe 7");
        let pose8 = truth(8) * truth(7).inverse() * pose7;
        let seen: Vec<_> = (160..220)
            .map(|j| {
                let at = pose8.inverse() * (truth(8) * truths[j].0);
                (ids.get(j).copied().ok_or(at), truths[j].1)
            })
            .collect();
        let made = add_keyframe(&mut map, 8, pose8, &seen)[40..].to_vec();
        assert_eq!(made.len(), 20);
        assert_eq!(map.keyframe(8).and_then(|k| k.parent()), Some(7));
        let relative: Vec<Point3<f64>> =
            made.iter().map(|&p| pose8 * map.point(p).expect("made").position).collect();
        pending.optimize();
        let report = pending.apply(&mut map);

        assert_eq!((report.graph_vertices, report.corrected_keyframes), (8, expected.corrected_keyframes));
        assert!(report.cost.1 < 0.5 * report.cost.0, "cost {:?}", report.cost);
        for k in without.keyframe_ids() {
            assert_eq!(map.keyframe_pose(k), without.keyframe_pose(k), "keyframe {k}");
        }
        for p in without.point_ids() {
            assert_eq!(map.point(p).map(|m| m.position), without.point(p).map(|m| m.position), "point {p}");
        }
        let (after7, after8) = (map.keyframe_pose(7).expect("7"), map.keyframe_pose(8).expect("8"));
        let moved = (after8 * after7.inverse()) * (pose8 * pose7.inverse()).inverse();
        assert!(moved.translation.vector.norm() < 1e-9 && moved.rotation.angle() < 1e-9, "{moved}");
        // Of keyframe 7's 0.4 m of drift, what the graph leaves (it spreads the loop's error).
        let left = (after7 * truth(7).inverse()).translation.vector.norm();
        assert!(left < 0.2, "keyframe 7 still {left} m off");
        for (&p, before) in made.iter().zip(&relative) {
            let now = after8 * map.point(p).expect("made").position;
            assert!((now - before).norm() < 1e-9, "point {p} moved by {}", (now - before).norm());
        }
    }
}
