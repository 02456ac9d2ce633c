//! A map's points: creation, observations by keyframes, fusion of duplicates, the
//! representative descriptor, the viewing range, and tracking's visible / found counters.

use geometry::nalgebra::{Point3, Vector3};

use crate::{KeyFrameId, Map, MapError, MapPoint, MapPointId, Observations, PointViewing, hamming};

impl Map {
    /// Adds a point created by `reference` and returns its id.
    pub fn add_point(
        &mut self,
        position: Point3<f64>,
        descriptor: [u8; 32],
        reference: KeyFrameId,
    ) -> Result<MapPointId, MapError> {
        if !self.keyframes.contains_key(&reference) {
            return Err(MapError::UnknownKeyFrame(reference));
        }
        let id = self.next_point;
        self.next_point += 1;
        self.points.insert(
            id,
            MapPoint {
                position,
                descriptor,
                reference,
                visible: 1,
                found: 1,
                observations: Observations::default(),
            },
        );
        Ok(id)
    }

    /// Records that keypoint `index` of `keyframe` observes `point` (on both sides).
    pub fn add_observation(
        &mut self,
        point: MapPointId,
        keyframe: KeyFrameId,
        index: usize,
    ) -> Result<(), MapError> {
        if !self.points.contains_key(&point) {
            return Err(MapError::UnknownPoint(point));
        }
        let kf = self.keyframes.get_mut(&keyframe).ok_or(MapError::UnknownKeyFrame(keyframe))?;
        let slot = kf.points.get_mut(index).ok_or(MapError::NoSuchKeypoint(keyframe, index))?;
        // A keypoint observes one point: a previous one loses this observation.
        if let Some(previous) = slot.replace(point)
            && previous != point
            && let Some(old) = self.points.get_mut(&previous)
        {
            old.observations.remove(&keyframe);
        }
        if let Some(mp) = self.points.get_mut(&point) {
            // A point is seen once per keyframe: an earlier keypoint of this keyframe lets go.
            if let Some(before) = mp.observations.insert(keyframe, index)
                && before != index
                && let Some(kf) = self.keyframes.get_mut(&keyframe)
            {
                kf.points[before] = None;
            }
        }
        Ok(())
    }

    /// Removes the observation of `point` by `keyframe` (an outlier after bundle adjustment); a
    /// point left without observations is erased.
    pub fn erase_observation(&mut self, point: MapPointId, keyframe: KeyFrameId) -> Result<(), MapError> {
        let mp = self.points.get_mut(&point).ok_or(MapError::UnknownPoint(point))?;
        if let Some(index) = mp.observations.remove(&keyframe)
            && let Some(kf) = self.keyframes.get_mut(&keyframe)
        {
            kf.points[index] = None;
        }
        if mp.observations.is_empty() {
            self.points.remove(&point);
        }
        Ok(())
    }

    /// Merges `from` into `into` (two points found to be the same): `into` takes every observation
    /// of `from` by a keyframe it is not seen by yet, and `from` is erased.
    pub fn replace_point(&mut self, from: MapPointId, into: MapPointId) -> Result<(), MapError> {
        if from == into {
            return Ok(());
        }
        if !self.points.contains_key(&into) {
            return Err(MapError::UnknownPoint(into));
        }
        let old = self.points.remove(&from).ok_or(MapError::UnknownPoint(from))?;
        for (kf, index) in old.observations {
            let already = self.points.get(&into).is_some_and(|p| p.observations.contains_key(&kf));
            if let Some(k) = self.keyframes.get_mut(&kf) {
                k.points[index] = if already { None } else { Some(into) };
            }
            if !already && let Some(p) = self.points.get_mut(&into) {
                p.observations.insert(kf, index);
            }
        }
        if let Some(p) = self.points.get_mut(&into) {
            p.visible += old.visible;
            p.found += old.found;
        }
        Ok(())
    }

    /// ORB-SLAM2's `ComputeDistinctiveDescriptors`: the point's descriptor becomes the one, among
    /// its observations' keypoint descriptors, with the least median Hamming distance to the
    /// others (the first such in keyframe order), so that it stays matchable as the point is
    /// seen from new places.
    pub fn update_descriptor(&mut self, point: MapPointId) -> Result<(), MapError> {
        let mp = self.points.get(&point).ok_or(MapError::UnknownPoint(point))?;
        let descriptors: Vec<[u8; 32]> = mp
            .observations
            .iter()
            .filter_map(|(k, &i)| self.keyframes.get(k).and_then(|kf| kf.descriptors.get(i)).copied())
            .collect();
        if descriptors.is_empty() {
            return Ok(());
        }
        let n = descriptors.len();
        let mut best = (u32::MAX, 0);
        let mut row = vec![0u32; n];
        for i in 0..n {
            for (j, d) in row.iter_mut().enumerate() {
                *d = hamming(&descriptors[i], &descriptors[j]);
            }
            row.sort_unstable();
            let median = row[(n - 1) / 2];
            if median < best.0 {
                best = (median, i);
            }
        }
        if let Some(mp) = self.points.get_mut(&point) {
            mp.descriptor = descriptors[best.1];
        }
        Ok(())
    }

    /// ORB-SLAM2's observation count of a point: a stereo observation counts twice.
    pub fn weighted_observations(&self, point: MapPointId) -> usize {
        self.points.get(&point).map_or(0, |mp| {
            mp.observations
                .iter()
                .map(|(kf, &i)| {
                    self.keyframes
                        .get(kf)
                        .and_then(|k| k.features.get(i))
                        .map_or(0, |f| 1 + usize::from(f.stereo.is_some()))
                })
                .sum()
        })
    }

    /// A point's viewing direction and distance range, from its observations (`scales`: the
    /// extractor's level scale factors); `None` for an unknown or unobserved point.
    pub fn viewing(&self, point: MapPointId, scales: &[f32]) -> Option<PointViewing> {
        let mp = self.points.get(&point)?;
        let mut normal = Vector3::zeros();
        for kf in mp.observations.keys().filter_map(|k| self.keyframes.get(k)) {
            let centre = kf.camera_from_world.inverse().translation.vector;
            normal += (mp.position.coords - centre).normalize();
        }
        let (reference, index) = match mp.observations.get(&mp.reference) {
            Some(&i) => (mp.reference, i),
            None => mp.observations.iter().next().map(|(k, i)| (*k, *i))?,
        };
        let kf = self.keyframes.get(&reference)?;
        let distance = (mp.position.coords - kf.camera_from_world.inverse().translation.vector).norm();
        let level = kf.features.get(index).map_or(0, |f| f.octave as usize);
        let scale = |l: usize| f64::from(scales.get(l).copied().unwrap_or(1.0));
        let max_distance_m = distance * scale(level);
        Some(PointViewing {
            normal: normal.try_normalize(1e-12).unwrap_or(normal),
            max_distance_m,
            min_distance_m: max_distance_m / scale(scales.len().saturating_sub(1)),
        })
    }

    /// Counts a tracked frame that had `point` in view (`found`: and matched it).
    pub fn count_sighting(&mut self, point: MapPointId, found: bool) {
        if let Some(p) = self.points.get_mut(&point) {
            p.visible += 1;
            p.found += u32::from(found);
        }
    }

    /// Removes a point and every observation of it.
    pub fn erase_point(&mut self, point: MapPointId) -> Result<(), MapError> {
        let mp = self.points.remove(&point).ok_or(MapError::UnknownPoint(point))?;
        for (kf, index) in mp.observations {
            if let Some(k) = self.keyframes.get_mut(&kf) {
                k.points[index] = None;
            }
        }
        Ok(())
    }
}
