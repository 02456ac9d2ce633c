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

use std::collections::{BTreeMap, BTreeSet};

use bundle_adjust::pose_graph::{Matrix7, PoseGraphOptions, Sim3Edge, Sim3Graph, optimize_sim3};
use geometry::sim3::Sim3;
use geometry::{Pinhole, Se3};
use map::{KeyFrameId, Map, MapPointId};

use crate::detect::{DetectedLoop, project_and_match};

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

    /// Corrects `map` for a detected loop (see the module documentation).
    pub fn correct(&mut self, map: &mut Map, found: &DetectedLoop) -> LoopCorrection {
        let start = std::time::Instant::now();
        let mut report = LoopCorrection::default();
        let current = found.current;
        let Some(current_pose) = map.keyframe(current).map(|k| k.camera_from_world) else { return report };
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
        for &(index, loop_point) in &found.matched_points {
            if map.point(loop_point).is_none() {
                continue;
            }
            match map.keyframe(current).and_then(|kf| kf.point(index)) {
                Some(own) if own != loop_point => {
                    if map.replace_point(own, loop_point).is_ok() {
                        report.fused_points += 1;
                    }
                }
                Some(_) => {}
                None => {
                    if map.add_observation(loop_point, current, index).is_ok() {
                        report.fused_points += 1;
                    }
                }
            }
        }
        // 2b. SearchAndFuse: the loop keyframe's neighbourhood, projected into each moved
        // keyframe, replaces the points it lands on and adds observations where there are none.
        let mut region: Vec<KeyFrameId> = map.covisible(found.matched, usize::MAX);
        region.push(found.matched);
        let loop_points: BTreeSet<MapPointId> = region
            .iter()
            .filter_map(|&k| map.keyframe(k))
            .flat_map(|kf| kf.points().map(|(_, p)| p))
            .collect();
        for &k in &group {
            let Some(kf) = map.keyframe(k) else { continue };
            let own: BTreeSet<MapPointId> = kf.points().map(|(_, p)| p).collect();
            let mut taken = vec![false; kf.features.len()];
            let pose = kf.camera_from_world;
            let matches = project_and_match(
                map,
                kf,
                &pose,
                loop_points.difference(&own).copied(),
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
                report.neighbourhood_fused += usize::from(fused);
            }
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
        let mut graph = Sim3Graph { poses, fixed, edges, fix_scale: self.fix_scale };
        report.graph_vertices = graph.poses.len();
        report.graph_edges = graph.edges.len();
        let options = PoseGraphOptions { max_iterations: 20, ..PoseGraphOptions::default() };
        if let Ok(summary) = optimize_sim3(&mut graph, &options) {
            report.cost = (summary.initial_cost, summary.final_cost);
        }
        // 5. Points follow the keyframe that corrected them in step 1, else their reference
        // keyframe (or any that sees them): `S_wr(after) · S_rw(before) · p`.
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
            let Some(&r) = reference.as_ref().and_then(|r| index.get(r)) else { continue };
            let position = graph.poses[r].transform_point(&before_graph[r].transform_point(&mp.position));
            let _ = map.set_position(p, position);
        }
        // Keyframes take their optimized poses, rigid: `[R | t/s]`.
        for (k, world_from_camera) in ids.iter().zip(&graph.poses) {
            if let Some(kf) = map.keyframe_mut(*k) {
                let mut p = world_from_camera.inverse().to_se3();
                p.rotation.renormalize();
                kf.camera_from_world = p;
            }
        }
        report.ms = start.elapsed().as_secs_f64() * 1e3;
        report
    }
}
