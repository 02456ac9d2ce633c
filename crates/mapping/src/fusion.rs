//! ORB-SLAM2's `SearchInNeighbors` and `Fuse`: the new keyframe's points searched in its
//! neighbours (and theirs in it), a match fusing the two points or adding an observation.

use std::collections::{BTreeMap, BTreeSet};

use geometry::nalgebra::Point3;
use map::{KeyFrameGrid, KeyFrameId, Map, MapEdit, MapPointId, PointViewing, hamming};

use crate::{LocalMapper, PAUSE_EVERY, TH_LOW};

impl LocalMapper {
    /// The best unmatched-or-any keypoint of `target` for a point at `position` with `descriptor`
    /// seen at `octave`, and the keypoint's current point: projection, window, level, stereo and
    /// χ² checks as ORB-SLAM2's `Fuse`.
    pub(crate) fn find_in(
        &self,
        map: &Map,
        grid: &KeyFrameGrid,
        target: KeyFrameId,
        position: &Point3<f64>,
        descriptor: &[u8; 32],
        view: Option<&PointViewing>,
    ) -> Option<(usize, Option<MapPointId>)> {
        let kf = map.keyframe(target)?;
        let p = kf.camera_from_world * position;
        if p.z <= 0.0 {
            return None;
        }
        let uv = self.camera.camera.project(&p)?;
        let (w, h) = (self.camera.size.0 as f64, self.camera.size.1 as f64);
        if uv.x < 0.0 || uv.y < 0.0 || uv.x >= w || uv.y >= h {
            return None;
        }
        // A map point is searched as ORB-SLAM2's `Fuse` does: within its scale-invariance
        // distances, under 60° from its mean viewing direction, at its predicted level or one
        // finer, in a window of that level's scale. A point still being made (a stereo keypoint's)
        // has no such range yet: any level, each candidate's own scale.
        let mut levels = 0..=self.camera.scales.len();
        if let Some(view) = view {
            let ray = position.coords - kf.camera_from_world.inverse().translation.vector;
            let distance = ray.norm();
            if distance < 0.8 * view.min_distance_m
                || distance > 1.2 * view.max_distance_m
                || ray.dot(&view.normal) < 0.5 * distance
            {
                return None;
            }
            let level = view.predicted_level(distance, &self.camera.scales);
            levels = level.saturating_sub(1)..=level;
        }
        let radius_base = self.config.fuse_radius;
        let ur = uv.x - self.camera.bf / p.z;
        let mut best: Option<(u32, usize)> = None;
        let max_radius = radius_base * self.camera.scales.last().copied().unwrap_or(1.0);
        for i in grid.near(&kf.features, uv.x as f32, uv.y as f32, max_radius) {
            let f = &kf.features[i];
            if !levels.contains(&(f.octave as usize)) {
                continue;
            }
            let scale = self.camera.scales.get(f.octave as usize).copied().unwrap_or(1.0);
            let radius = f64::from(radius_base * scale);
            let (ex, ey) = (uv.x - f64::from(f.x), uv.y - f64::from(f.y));
            let information = 1.0 / f64::from(scale * scale);
            let chi2 = match f.stereo {
                Some((u_right, _)) => {
                    let er = ur - f64::from(u_right);
                    (ex * ex + ey * ey + er * er) * information
                }
                None => (ex * ex + ey * ey) * information,
            };
            let limit = if f.stereo.is_some() {
                bundle_adjust::pose::CHI2_STEREO
            } else {
                bundle_adjust::pose::CHI2_MONO
            };
            if ex.abs() > radius || ey.abs() > radius || chi2 > limit {
                continue;
            }
            let d = hamming(descriptor, &kf.descriptors[i]);
            if d <= TH_LOW && best.is_none_or(|(bd, _)| d < bd) {
                best = Some((d, i));
            }
        }
        best.map(|(_, i)| (i, kf.point(i)))
    }

    /// The window-search grid of keyframe `k`, built on first use.
    pub(crate) fn grid<'g>(
        &self,
        grids: &'g mut BTreeMap<KeyFrameId, KeyFrameGrid>,
        map: &Map,
        k: KeyFrameId,
    ) -> Option<&'g KeyFrameGrid> {
        let features = &map.keyframe(k)?.features;
        Some(grids.entry(k).or_insert_with(|| KeyFrameGrid::new(features)))
    }

    /// ORB-SLAM2's `SearchInNeighbors`: the keyframe's points are searched in its neighbours (and
    /// theirs), and the neighbours' points in the keyframe; a match on a keypoint without a point
    /// adds an observation, a match on one with another point merges the two (the more observed
    /// one stays).
    pub(crate) fn fuse(
        &self,
        edit: &mut impl MapEdit,
        keyframe: KeyFrameId,
        neighbours: &[KeyFrameId],
        grids: &mut BTreeMap<KeyFrameId, KeyFrameGrid>,
    ) -> usize {
        let map = edit.map();
        let mut targets: BTreeSet<KeyFrameId> = BTreeSet::new();
        for &k in neighbours {
            targets.insert(k);
            for k2 in map.covisible(k, self.config.second_neighbours) {
                if k2 != keyframe {
                    targets.insert(k2);
                }
            }
        }
        let mut fused = 0;
        // Keyframe → targets.
        for &target in &targets {
            let map = edit.map();
            let Some(grid) = self.grid(grids, map, target) else { continue };
            let points: Vec<MapPointId> =
                map.keyframe(keyframe).map(|k| k.points().map(|(_, p)| p).collect()).unwrap_or_default();
            fused += self.fuse_into(edit, grid, target, &points);
        }
        // Targets → keyframe.
        let map = edit.map();
        let mut theirs: BTreeSet<MapPointId> = BTreeSet::new();
        for &target in &targets {
            if let Some(t) = map.keyframe(target) {
                theirs.extend(t.points().map(|(_, p)| p));
            }
        }
        if let Some(grid) = self.grid(grids, map, keyframe) {
            let points: Vec<MapPointId> = theirs.into_iter().collect();
            fused += self.fuse_into(edit, grid, keyframe, &points);
        }
        let map = edit.map();
        let _ = map.update_connections(keyframe);
        for target in targets {
            let _ = map.update_connections(target);
        }
        fused
    }

    pub(crate) fn fuse_into(
        &self,
        edit: &mut impl MapEdit,
        grid: &KeyFrameGrid,
        target: KeyFrameId,
        points: &[MapPointId],
    ) -> usize {
        let mut fused = 0;
        for (n, &p) in points.iter().enumerate() {
            if n % PAUSE_EVERY == PAUSE_EVERY - 1 {
                edit.pause();
            }
            let map = edit.map();
            let Some(mp) = map.point(p) else { continue };
            if mp.observations().contains_key(&target) {
                continue;
            }
            let (position, descriptor) = (mp.position, mp.descriptor);
            let view = map.viewing(p, &self.camera.scales);
            let Some((i, existing)) = self.find_in(map, grid, target, &position, &descriptor, view.as_ref())
            else {
                continue;
            };
            match existing {
                None => {
                    if map.add_observation(p, target, i).is_ok() {
                        fused += 1;
                    }
                }
                Some(q) if q != p => {
                    let (keep, drop) = if map.weighted_observations(q) >= map.weighted_observations(p) {
                        (q, p)
                    } else {
                        (p, q)
                    };
                    if map.replace_point(drop, keep).is_ok() {
                        fused += 1;
                    }
                }
                Some(_) => {}
            }
        }
        fused
    }
}
