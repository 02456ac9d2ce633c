//! Loop detection as ORB-SLAM2's `LoopClosing::DetectLoop` and `ComputeSim3`: bag-of-words
//! candidates that stay consistent over three keyframes, then a geometric check —
//! keyframe-to-keyframe bag-of-words matches of map points, a similarity by RANSAC on them
//! (three-point Umeyama/Horn fits, inliers by reprojection in both keyframes; the scale held at 1
//! for stereo and RGB-D, free for a monocular map, [`LoopConfig::fix_scale`]), a projection of
//! the candidate's neighbourhood into the current keyframe, the similarity refined on the
//! reprojection error of those matches, and a second projection from it that must find enough
//! matches. Then, not in ORB-SLAM2, the current keyframe's best covisible keyframes must see the
//! same place from where the loop puts them ([`LoopConfig::neighbours_to_confirm`]).
//!
//! This finds loops and the pose they imply for the current keyframe; [`crate::correct`]
//! corrects the map.

use std::collections::BTreeSet;

use bundle_adjust::pose::{Measurement, Observation, optimize_pose};
use geometry::nalgebra::{Point3, Vector2};
use geometry::sim3::Sim3;
use geometry::{Pinhole, Se3, SplitMix64, umeyama};
use map::{KeyFrame, KeyFrameGrid, KeyFrameId, Map, MapPointId, PointViewing};
use orb_features::matching::{HISTO_LENGTH, TH_LOW, nearest_two, rotation_bin, three_maxima};

/// Thresholds of loop detection (ORB-SLAM2's values by default).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LoopConfig {
    /// Consecutive keyframes a candidate group must be seen in (ORB-SLAM2: 3).
    pub consistency: usize,
    /// Bag-of-words matches a candidate needs before RANSAC (20).
    pub min_bow_matches: usize,
    /// RANSAC inliers of the rigid motion (20).
    pub min_inliers: usize,
    /// Matches after projecting the candidate's neighbourhood (40).
    pub min_matches: usize,
    /// Keyframes after a loop before the next can be detected (10).
    pub keyframes_after_loop: u64,
    /// Fraction of the matched region's points in view (and at a matchable distance and angle)
    /// that the projection must match. Not in ORB-SLAM2, whose absolute 40 admits false loops
    /// on periodic façades: on the KITTI 06 replay a false loop matched 57 of 3 744 points in
    /// view (1.5 %), every true loop at least 7 %.
    pub min_match_fraction: f64,
    /// How far the loop may move the current keyframe, as a fraction of the path its map
    /// travelled since the matched keyframe (keyframe to keyframe), when both are in one map of
    /// the atlas (a loop between two maps merges them, and moves the newer one by wherever its
    /// start put it). Not in ORB-SLAM2: a loop is
    /// a correction of drift, and drift is a few percent of the path, while a false loop between
    /// two look-alike places of one street moves the keyframe by about the whole path (the
    /// paced KITTI 04 replay: 340 m over 340 m). Scale-free, so it holds for monocular maps too.
    pub max_correction_fraction: f64,
    /// Hold the loop's scale at 1 (ORB-SLAM2's `bFixScale`: stereo and RGB-D maps are metric);
    /// `false` for a monocular map, whose loops also correct its scale drift.
    pub fix_scale: bool,
    /// Of the current keyframe's best covisible keyframes (up to [`NEIGHBOURS_CHECKED`]), how
    /// many must confirm the loop: moved with the current keyframe to where the loop puts it,
    /// the matched neighbourhood projected into each must match at least half of `min_matches`
    /// and `min_match_fraction` of its points in view. Not in ORB-SLAM2 (0 turns it off), whose
    /// loop rests on the current keyframe alone: a loop is then a claim about a place the map
    /// saw from several keyframes, not about one image.
    pub neighbours_to_confirm: usize,
}

/// Covisible keyframes of the current one that [`LoopConfig::neighbours_to_confirm`] looks at.
pub const NEIGHBOURS_CHECKED: usize = 3;

impl Default for LoopConfig {
    fn default() -> Self {
        Self {
            consistency: 3,
            min_bow_matches: 20,
            min_inliers: 20,
            min_matches: 40,
            keyframes_after_loop: 10,
            min_match_fraction: 0.04,
            max_correction_fraction: 0.25,
            fix_scale: true,
            neighbours_to_confirm: 2,
        }
    }
}

/// A loop found between the current keyframe and an older one.
#[derive(Clone, Debug, PartialEq)]
pub struct DetectedLoop {
    /// The new keyframe.
    pub current: KeyFrameId,
    /// The keyframe it closes the loop with.
    pub matched: KeyFrameId,
    /// Sequence indices of the frames the two keyframes were made from: `(current, matched)`.
    pub frames: (usize, usize),
    /// `current_from_matched`, from the matched points (scale 1 unless
    /// [`LoopConfig::fix_scale`] is off).
    pub current_from_matched: Sim3,
    /// The current keyframe's pose the loop implies, `camera_from_world` in the matched
    /// keyframe's world (what loop correction moves it to; a similarity whose scale tells how
    /// much a monocular map's scale drifted since the matched keyframe).
    pub corrected_camera_from_world: Sim3,
    /// How far the loop moves the current keyframe's camera centre, in the map's units (metres
    /// for a metric map): the drift it corrects.
    pub correction: f64,
    /// The path from the matched keyframe to the current one, keyframe to keyframe, in the map's
    /// units ([`LoopConfig::max_correction_fraction`] bounds `correction` by it).
    pub path_length: f64,
    /// RANSAC inliers among the bag-of-words matches.
    pub inliers: usize,
    /// Matches after projecting the matched keyframe's neighbourhood.
    pub matches: usize,
    /// Those matches: `(keypoint of the current keyframe, map point of the loop's side)`.
    pub matched_points: Vec<(usize, MapPointId)>,
}

impl DetectedLoop {
    /// The same loop seen from its matched keyframe, so that correcting it moves the matched
    /// keyframe's side onto the current one's (a merge's seam crossed by a loop,
    /// [`crate::seam::loop_crossing`]): its matched points are the matched keyframe's keypoints
    /// of the loop's points, with the current keyframe's points at them. `None` when either
    /// keyframe has gone from `map`.
    pub fn reversed(&self, map: &Map) -> Option<Self> {
        let current_pose = map.keyframe_pose(self.current)?;
        let matched_pose = map.keyframe_pose(self.matched)?;
        let matched_from_current = self.current_from_matched.inverse();
        let corrected = matched_from_current.compose(&Sim3::from_se3(&current_pose));
        let correction =
            (centre(&matched_pose) - corrected.inverse().transform_point(&Point3::origin())).norm();
        let current = map.keyframe(self.current)?;
        let matched_points = self
            .matched_points
            .iter()
            .filter_map(|&(i, loop_point)| {
                let j = *map.point(loop_point)?.observations().get(&self.matched)?;
                Some((j, current.point(i)?))
            })
            .collect();
        Some(Self {
            current: self.matched,
            matched: self.current,
            frames: (self.frames.1, self.frames.0),
            current_from_matched: matched_from_current,
            corrected_camera_from_world: corrected,
            correction,
            matched_points,
            ..self.clone()
        })
    }
}

/// A loop that held on the current keyframe but that its neighbours did not confirm
/// ([`LoopConfig::neighbours_to_confirm`]).
#[derive(Clone, Debug, PartialEq)]
pub struct RefusedLoop {
    /// The new keyframe.
    pub current: KeyFrameId,
    /// The keyframe the loop would have closed with.
    pub matched: KeyFrameId,
    /// Sequence indices of the frames of the two keyframes: `(current, matched)`.
    pub frames: (usize, usize),
    /// `current_from_matched` as the loop estimated it (scale 1 unless
    /// [`LoopConfig::fix_scale`] is off).
    pub current_from_matched: Sim3,
    /// Neighbours that confirmed it.
    pub confirmed: usize,
}

/// What loop detection found for one keyframe.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LoopSearch {
    /// The loop, when one was verified.
    pub found: Option<DetectedLoop>,
    /// Candidates refused before it (or instead of one) by the neighbourhood check.
    pub refused: Vec<RefusedLoop>,
}

/// The outcome of [`LoopDetector::verify`] for a candidate that passed the current keyframe's
/// checks.
enum LoopVerdict {
    Found(DetectedLoop),
    Refused(RefusedLoop),
}

/// Detects loops keyframe after keyframe; keeps the consistency groups between calls.
#[derive(Clone, Debug)]
pub struct LoopDetector {
    config: LoopConfig,
    camera: Pinhole,
    /// Scale factor of each pyramid level.
    scales: Vec<f32>,
    groups: Vec<(BTreeSet<KeyFrameId>, usize)>,
    last_loop: Option<KeyFrameId>,
}

impl LoopDetector {
    /// A detector for keyframes seen by `camera`, with the extractor's level `scales`.
    pub fn new(config: LoopConfig, camera: Pinhole, scales: Vec<f32>) -> Self {
        Self { config, camera, scales, groups: Vec::new(), last_loop: None }
    }

    /// Looks for a loop closed by keyframe `current` (call once per new keyframe, in order).
    pub fn detect(&mut self, map: &Map, current: KeyFrameId) -> LoopSearch {
        let Some(kf) = map.keyframe(current) else { return LoopSearch::default() };
        if kf.bow().is_empty()
            || self.last_loop.is_some_and(|l| current < l + self.config.keyframes_after_loop)
        {
            return LoopSearch::default();
        }
        // The lowest score against its covisible keyframes sets the bar for candidates.
        let neighbours = map.covisible(current, usize::MAX);
        let min_score = neighbours
            .iter()
            .filter_map(|&n| map.keyframe(n))
            .filter(|n| !n.bow().is_empty())
            .map(|n| kf.bow().score(n.bow()))
            .fold(1.0f64, f64::min);
        let candidates = map.loop_candidates(current, min_score);
        let consistent = self.consistent(map, &candidates);
        let mut search = LoopSearch::default();
        for candidate in consistent {
            match self.verify(map, current, candidate) {
                Some(LoopVerdict::Found(found)) => {
                    self.last_loop = Some(current);
                    search.found = Some(found);
                    break;
                }
                Some(LoopVerdict::Refused(refused)) => search.refused.push(refused),
                None => {}
            }
        }
        search
    }

    /// ORB-SLAM2's covisibility consistency: a candidate's group (it and its connected
    /// keyframes) must share a keyframe with a group of the previous call, `consistency` calls in
    /// a row.
    fn consistent(&mut self, map: &Map, candidates: &[KeyFrameId]) -> Vec<KeyFrameId> {
        let mut next: Vec<(BTreeSet<KeyFrameId>, usize)> = Vec::new();
        let mut taken = vec![false; self.groups.len()];
        let mut enough = Vec::new();
        for &c in candidates {
            let Some(kf) = map.keyframe(c) else { continue };
            let group: BTreeSet<KeyFrameId> = std::iter::once(c).chain(kf.connected()).collect();
            let mut seen_before = false;
            let mut counted = false;
            for (i, (previous, count)) in self.groups.iter().enumerate() {
                if group.intersection(previous).next().is_none() {
                    continue;
                }
                seen_before = true;
                let count = count + 1;
                if !taken[i] {
                    next.push((group.clone(), count));
                    taken[i] = true;
                }
                if count >= self.config.consistency && !counted {
                    enough.push(c);
                    counted = true;
                }
            }
            if !seen_before {
                next.push((group, 0));
            }
        }
        self.groups = next;
        enough
    }

    fn verify(&self, map: &Map, current: KeyFrameId, candidate: KeyFrameId) -> Option<LoopVerdict> {
        let (kc, km) = (map.keyframe(current)?, map.keyframe(candidate)?);
        let matches = match_keyframes(map, kc, km);
        if matches.len() < self.config.min_bow_matches {
            return None;
        }
        // Both sides' points in their own camera frames.
        let in_current: Vec<Point3<f64>> = matches
            .iter()
            .map(|m| kc.camera_from_world * map.point(m.2).map_or(Point3::origin(), |p| p.position))
            .collect();
        let in_matched: Vec<Point3<f64>> = matches
            .iter()
            .map(|m| km.camera_from_world * map.point(m.3).map_or(Point3::origin(), |p| p.position))
            .collect();
        let (current_from_matched, inliers) =
            self.ransac(kc, km, &matches, &in_current, &in_matched, current ^ candidate)?;
        let corrected = current_from_matched.compose(&Sim3::from_se3(&km.camera_from_world));
        let correction =
            (centre(&kc.camera_from_world) - corrected.inverse().transform_point(&Point3::origin())).norm();
        let path_length = path_length(map, candidate, current);
        // Between two maps of the atlas the correction is where the newer map's dead-reckoned
        // start put it, not drift: no bound.
        let same_map = map.map_of(current) == map.map_of(candidate);
        let too_far =
            |correction: f64| same_map && correction > self.config.max_correction_fraction * path_length;
        if too_far(correction) {
            return None;
        }
        // The matched keyframe's neighbourhood, projected into the current keyframe.
        let mut region: Vec<KeyFrameId> = map.covisible(candidate, usize::MAX);
        region.push(candidate);
        let mut points: BTreeSet<MapPointId> = BTreeSet::new();
        for k in region {
            if let Some(n) = map.keyframe(k) {
                points.extend(n.points().map(|(_, p)| p));
            }
        }
        let region = search_points(map, points.iter().copied(), &self.scales);
        let seeds: Vec<(usize, MapPointId)> = inliers.iter().map(|&i| (matches[i].0, matches[i].3)).collect();
        let (first, _) = self.search_region(map, kc, &corrected, &region, &seeds);
        // ORB-SLAM2's `OptimizeSim3` and the search after it: the similarity refined on the
        // reprojection error of every match, then the neighbourhood searched again from it.
        let corrected = self.refine(map, kc, &corrected, &first)?;
        let (matched_points, projectable) = self.search_region(map, kc, &corrected, &region, &[]);
        let found = matched_points.len();
        let confirms = |found: usize, projectable: usize, min_matches: usize| {
            found >= min_matches && found as f64 >= self.config.min_match_fraction * projectable.max(1) as f64
        };
        if !confirms(found, projectable, self.config.min_matches) {
            return None;
        }
        let current_from_matched = corrected.compose(&Sim3::from_se3(&km.camera_from_world.inverse()));
        let correction =
            (centre(&kc.camera_from_world) - corrected.inverse().transform_point(&Point3::origin())).norm();
        if too_far(correction) {
            return None;
        }
        let refused = |confirmed| {
            LoopVerdict::Refused(RefusedLoop {
                current,
                matched: candidate,
                frames: (kc.frame_index, km.frame_index),
                current_from_matched,
                confirmed,
            })
        };
        // The current keyframe's best neighbours, moved with it, see the same place.
        if self.config.neighbours_to_confirm > 0 {
            let neighbours = map.covisible(current, NEIGHBOURS_CHECKED);
            let confirmed = neighbours
                .iter()
                .filter_map(|&n| map.keyframe(n))
                .filter(|n| {
                    let pose = Sim3::from_se3(&(n.camera_from_world * kc.camera_from_world.inverse()))
                        .compose(&corrected);
                    let (found, projectable) = self.search_region(map, n, &pose, &region, &[]);
                    confirms(found.len(), projectable, self.config.min_matches / 2)
                })
                .count();
            if confirmed < self.config.neighbours_to_confirm.min(neighbours.len().max(1)) {
                return Some(refused(confirmed));
            }
        }
        Some(LoopVerdict::Found(DetectedLoop {
            current,
            matched: candidate,
            frames: (kc.frame_index, km.frame_index),
            current_from_matched,
            corrected_camera_from_world: corrected,
            correction,
            path_length,
            inliers: inliers.len(),
            matches: found,
            matched_points,
        }))
    }

    /// The region's points matched in keyframe `kf` seen from `camera_from_world` (a similarity:
    /// its `[R | t/s]` reprojects as it does), after the `seeds` already matched: the matches
    /// and how many region points were in view.
    fn search_region(
        &self,
        map: &Map,
        kf: &KeyFrame,
        camera_from_world: &Sim3,
        region: &[SearchPoint],
        seeds: &[(usize, MapPointId)],
    ) -> (Vec<(usize, MapPointId)>, usize) {
        let mut taken: Vec<bool> = vec![false; kf.features.len()];
        for &(i, _) in seeds {
            taken[i] = true;
        }
        let known: BTreeSet<MapPointId> = seeds.iter().map(|&(_, p)| p).collect();
        let mut projectable = seeds.len();
        let mut matched = seeds.to_vec();
        matched.extend(project_and_match(
            map,
            kf,
            &camera_from_world.to_se3(),
            region.iter().filter(|p| !known.contains(&p.id)),
            &self.camera,
            &self.scales,
            10.0,
            &mut taken,
            &mut projectable,
        ));
        (matched, projectable)
    }

    /// The similarity `camera_from_world` of keyframe `kf` refined on the reprojection error of
    /// `matches` (its scale kept: the reprojection of `[R | t/s]` is the similarity's); `None`
    /// when under `min_inliers` of them are inliers.
    fn refine(
        &self,
        map: &Map,
        kf: &KeyFrame,
        initial: &Sim3,
        matches: &[(usize, MapPointId)],
    ) -> Option<Sim3> {
        let observations: Vec<Observation> = matches
            .iter()
            .filter_map(|&(i, p)| {
                let f = &kf.features[i];
                let s = f64::from(self.scales.get(f.octave as usize).copied().unwrap_or(1.0));
                map.point(p).map(|mp| Observation {
                    point_in_world: mp.position,
                    measurement: Measurement::Mono(Vector2::new(f64::from(f.x), f64::from(f.y))),
                    information: 1.0 / (s * s),
                })
            })
            .collect();
        let estimate = optimize_pose(&self.camera, 0.0, initial.to_se3(), &observations);
        if estimate.inlier_count < self.config.min_inliers {
            return None;
        }
        let pose = estimate.camera_from_world;
        Some(Sim3::new(pose.rotation, pose.translation.vector * initial.scale, initial.scale))
    }

    /// Whether `point_in_camera` reprojects onto feature `f` of `kf` within χ²(2) 9.21 · σ².
    fn reprojects(&self, kf: &KeyFrame, f: usize, point_in_camera: &Point3<f64>) -> bool {
        let Some(uv) = self.camera.project(point_in_camera) else { return false };
        let feature = &kf.features[f];
        let s = f64::from(self.scales.get(feature.octave as usize).copied().unwrap_or(1.0));
        (uv - Vector2::new(f64::from(feature.x), f64::from(feature.y))).norm_squared() < 9.21 * s * s
    }

    /// A similarity `current_from_matched` by RANSAC on three-point Umeyama fits (the scale 1
    /// when it is fixed), refined on the inliers of the best one; `None` under `min_inliers`.
    fn ransac(
        &self,
        kc: &KeyFrame,
        km: &KeyFrame,
        matches: &[(usize, usize, MapPointId, MapPointId)],
        in_current: &[Point3<f64>],
        in_matched: &[Point3<f64>],
        seed: u64,
    ) -> Option<(Sim3, Vec<usize>)> {
        let n = matches.len();
        let inliers_of = |t: &Sim3| -> Vec<usize> {
            let inverse = t.inverse();
            (0..n)
                .filter(|&i| {
                    self.reprojects(kc, matches[i].0, &t.transform_point(&in_matched[i]))
                        && self.reprojects(km, matches[i].1, &inverse.transform_point(&in_current[i]))
                })
                .collect()
        };
        let fit = |set: &[usize]| -> Option<Sim3> {
            let src: Vec<Point3<f64>> = set.iter().map(|&i| in_matched[i]).collect();
            let dst: Vec<Point3<f64>> = set.iter().map(|&i| in_current[i]).collect();
            umeyama(&src, &dst, !self.config.fix_scale).ok()
        };
        let mut rng = SplitMix64::new(seed);
        // As ORB-SLAM2's Sim3Solver: probability 0.99, at most 300 sets.
        let epsilon = (self.config.min_inliers as f64 / n as f64).min(1.0);
        let iterations = ((0.01f64).ln() / (1.0 - epsilon.powi(3)).ln()).ceil().clamp(1.0, 300.0) as usize;
        let mut best: Option<(Sim3, Vec<usize>)> = None;
        let mut order: Vec<usize> = (0..n).collect();
        for _ in 0..iterations {
            for k in 0..3 {
                let j = k + rng.below(n - k);
                order.swap(k, j);
            }
            let Some(t) = fit(&order[..3]) else { continue };
            let inliers = inliers_of(&t);
            if inliers.len() >= self.config.min_inliers
                && best.as_ref().is_none_or(|(_, b)| inliers.len() > b.len())
            {
                best = Some((t, inliers));
            }
        }
        let (t, inliers) = best?;
        let refined = fit(&inliers).unwrap_or(t);
        let refined_inliers = inliers_of(&refined);
        if refined_inliers.len() >= inliers.len() {
            Some((refined, refined_inliers))
        } else {
            Some((t, inliers))
        }
    }
}

/// Camera centre of a `camera_from_world` pose, in the world.
fn centre(camera_from_world: &Se3) -> Point3<f64> {
    Point3::from(camera_from_world.inverse().translation.vector)
}

/// Length of the path from keyframe `from` to keyframe `to` through the map's keyframes made
/// between them (in the map's units).
fn path_length(map: &Map, from: KeyFrameId, to: KeyFrameId) -> f64 {
    let centres: Vec<Point3<f64>> = map
        .keyframe_ids()
        .filter(|k| (from..=to).contains(k))
        .filter_map(|k| map.keyframe(k))
        .map(|kf| centre(&kf.camera_from_world))
        .collect();
    centres.windows(2).map(|w| (w[1] - w[0]).norm()).sum()
}

/// A map point as [`project_and_match`] searches for it: where it is, its descriptor and from
/// where it can be matched, read from the map once for every keyframe it is searched in (as
/// ORB-SLAM2 keeps a point's normal and distances until an update).
#[derive(Clone, Copy, Debug)]
pub(crate) struct SearchPoint {
    pub(crate) id: MapPointId,
    /// World position, metres.
    pub(crate) position: Point3<f64>,
    pub(crate) descriptor: [u8; 32],
    pub(crate) view: PointViewing,
}

/// The [`SearchPoint`]s of `points` (those still in the map, in the order given).
pub(crate) fn search_points(
    map: &Map,
    points: impl Iterator<Item = MapPointId>,
    scales: &[f32],
) -> Vec<SearchPoint> {
    points
        .filter_map(|id| {
            let (mp, view) = (map.point(id)?, map.viewing(id, scales)?);
            Some(SearchPoint { id, position: mp.position, descriptor: mp.descriptor, view })
        })
        .collect()
}

/// ORB-SLAM2's `SearchByProjection(KeyFrame, Scw, …)` and `Fuse(KeyFrame, Scw, …)`: each of
/// `points` seen from `camera_from_world` — in front, in the image, within its scale-invariance
/// distances, under 60° from its mean viewing direction — is matched to the nearest descriptor
/// (≤ `TH_LOW`) among the keyframe's free keypoints at its predicted level or one finer within
/// `radius_px` × that level's scale. Matched keypoints are marked in `taken`; `projectable`
/// counts the points that passed the geometric checks. Returns `(keypoint, point)` pairs.
#[expect(clippy::too_many_arguments, reason = "one search, its pose, camera and bookkeeping")]
pub(crate) fn project_and_match<'a>(
    map: &Map,
    kf: &KeyFrame,
    camera_from_world: &Se3,
    points: impl Iterator<Item = &'a SearchPoint>,
    camera: &Pinhole,
    scales: &[f32],
    radius_px: f64,
    taken: &mut [bool],
    projectable: &mut usize,
) -> Vec<(usize, MapPointId)> {
    let centre = camera_from_world.inverse().translation.vector;
    let top = scales.len().saturating_sub(1);
    let grid = KeyFrameGrid::new(&kf.features);
    let mut out = Vec::new();
    let mut candidates = Vec::new();
    for &SearchPoint { id: p, position, descriptor, view } in points {
        if map.point(p).is_none() {
            continue;
        }
        let Some(uv) = camera.project(&(camera_from_world * position)) else { continue };
        let ray = position.coords - centre;
        let distance = ray.norm();
        if distance < 0.8 * view.min_distance_m || distance > 1.2 * view.max_distance_m {
            continue;
        }
        if ray.dot(&view.normal) < 0.5 * distance {
            continue;
        }
        *projectable += 1;
        let level = view.predicted_level(distance, scales).min(top);
        let radius = radius_px * f64::from(scales.get(level).copied().unwrap_or(1.0));
        // The grid's window, a pixel wider than the exact test (which is in f64), in index order
        // so that ties go to the lower index.
        candidates.clear();
        candidates.extend(grid.near(&kf.features, uv.x as f32, uv.y as f32, radius as f32 + 1.0).filter(
            |&i| {
                let f = &kf.features[i];
                let l = f.octave as usize;
                !taken[i]
                    && (l + 1 == level || l == level)
                    && (f64::from(f.x) - uv.x).abs() < radius
                    && (f64::from(f.y) - uv.y).abs() < radius
            },
        ));
        candidates.sort_unstable();
        if let Some((i, best, _)) =
            nearest_two(&descriptor, candidates.iter().map(|&i| (i, kf.descriptors[i])))
            && best <= TH_LOW
        {
            taken[i] = true;
            out.push((i, p));
        }
    }
    out
}

/// Keyframe-to-keyframe bag-of-words matching of map points (ORB-SLAM2's
/// `SearchByBoW(KeyFrame, KeyFrame)`, ratio 0.75, rotation check): `(keypoint in a, keypoint in
/// b, point of a, point of b)`.
pub fn match_keyframes(map: &Map, a: &KeyFrame, b: &KeyFrame) -> Vec<(usize, usize, MapPointId, MapPointId)> {
    let mut taken = vec![false; b.features.len()];
    let mut found: Vec<(usize, usize, MapPointId, MapPointId)> = Vec::new();
    let mut bins: Vec<Vec<usize>> = vec![Vec::new(); HISTO_LENGTH];
    for (in_a, in_b) in a.feature_vector().common(b.feature_vector()) {
        for &i in in_a {
            let i = i as usize;
            let Some(pa) = a.point(i).filter(|p| map.point(*p).is_some()) else { continue };
            let free = in_b
                .iter()
                .map(|&j| j as usize)
                .filter(|&j| !taken[j] && b.point(j).is_some_and(|p| map.point(p).is_some()));
            let Some((j, best, second)) = nearest_two(&a.descriptors[i], free.map(|j| (j, b.descriptors[j])))
            else {
                continue;
            };
            if best <= TH_LOW
                && (best as f32) < 0.75 * second as f32
                && let Some(pb) = b.point(j)
            {
                taken[j] = true;
                bins[rotation_bin(a.features[i].angle_deg, b.features[j].angle_deg)].push(found.len());
                found.push((i, j, pa, pb));
            }
        }
    }
    let counts: [usize; HISTO_LENGTH] = std::array::from_fn(|k| bins[k].len());
    let keep = three_maxima(&counts);
    let mut kept = vec![false; found.len()];
    for (k, members) in bins.iter().enumerate() {
        if keep.contains(&Some(k)) {
            for &m in members {
                kept[m] = true;
            }
        }
    }
    found.into_iter().zip(kept).filter(|(_, k)| *k).map(|(m, _)| m).collect()
}
