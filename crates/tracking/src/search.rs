//! Guided matching by projection, as ORB-SLAM2's `ORBmatcher::SearchByProjection`: points with a
//! known position are projected into a frame with a predicted pose, and each takes the best
//! keypoint near its projection (descriptor distance, ratio test, rotation consistency), and
//! matching through the bag-of-words direct index, as `ORBmatcher::SearchByBoW`.

use geometry::Se3;
use geometry::nalgebra::Point3;
use orb_features::matching::{HISTO_LENGTH, TH_LOW, nearest_two, rotation_bin, three_maxima};

use map::bow::FeatureVector;
use map::{KeyFrame, Map, MapPointId};

use crate::frame::Frame;

/// A point to look for: world position, descriptor, and the level and angle it was seen at.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ProjectedPoint {
    /// Position, world frame, metres.
    pub position: Point3<f64>,
    /// Its descriptor.
    pub descriptor: [u8; 32],
    /// Pyramid level of the observation it comes from.
    pub octave: u8,
    /// Keypoint angle of that observation, degrees (for the rotation check).
    pub angle_deg: f32,
}

/// How [`search_by_projection`] searches.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SearchParams {
    /// Search radius in pixels at level 0, scaled by the point's level (ORB-SLAM2: 7 for stereo
    /// tracking with the motion model, 15 for monocular, 1–5 for the local map).
    pub radius_factor: f32,
    /// Best-to-second-best ratio test, when set (ORB-SLAM2: 0.8 for the local map).
    pub ratio: Option<f32>,
    /// Keep only the matches of the three dominant relative rotations.
    pub check_rotation: bool,
    /// Largest descriptor distance of a match (ORB-SLAM2: `TH_HIGH` = 100; 64 in the second
    /// pass of relocalization).
    pub max_distance: u32,
}

/// For each point, the index of the frame keypoint it matched, if any. `taken` marks keypoints
/// already matched: they are skipped, and the new matches are marked.
pub fn search_by_projection(
    frame: &Frame,
    camera_from_world: &Se3,
    points: &[ProjectedPoint],
    params: SearchParams,
    taken: &mut [bool],
) -> Vec<Option<usize>> {
    let SearchParams { radius_factor, ratio, check_rotation, max_distance } = params;
    let mut result = vec![None; points.len()];
    let (w, h) = (frame.setup.size.0 as f64, frame.setup.size.1 as f64);
    let n_levels = frame.scales.len() as i32;
    let mut bins: Vec<Vec<usize>> = vec![Vec::new(); HISTO_LENGTH];
    let mut candidates = Vec::new();
    for (pi, point) in points.iter().enumerate() {
        let p = camera_from_world * point.position;
        let Some(uv) = frame.camera().project(&p) else { continue };
        if uv.x < 0.0 || uv.y < 0.0 || uv.x >= w || uv.y >= h {
            continue;
        }
        let octave = i32::from(point.octave);
        let radius = radius_factor * frame.scales[point.octave as usize];
        let levels = (octave - 1).max(0) as u8..=(octave + 1).min(n_levels - 1) as u8;
        candidates.clear();
        frame.grid.in_area(
            &frame.features.keypoints,
            (uv.x as f32, uv.y as f32),
            radius,
            levels,
            &mut candidates,
        );
        let bf = frame.setup.rig.bf();
        let eligible = candidates.iter().copied().filter(|&i| {
            // A stereo keypoint must also agree in the right image.
            !taken[i]
                && frame.stereo[i]
                    .is_none_or(|m| (uv.x - bf / p.z - f64::from(m.u_right)).abs() <= f64::from(radius))
        });
        let Some((i, best, second)) =
            nearest_two(&point.descriptor, eligible.map(|i| (i, frame.features.descriptors[i])))
        else {
            continue;
        };
        // ORB-SLAM2's projection searches reject only a best strictly above ratio × second.
        if best > max_distance || ratio.is_some_and(|r| second != u32::MAX && best as f32 > r * second as f32)
        {
            continue;
        }
        taken[i] = true;
        result[pi] = Some(i);
        if check_rotation {
            bins[rotation_bin(point.angle_deg, frame.features.keypoints[i].angle_deg)].push(pi);
        }
    }
    if check_rotation {
        let counts: [usize; HISTO_LENGTH] = std::array::from_fn(|b| bins[b].len());
        let keep = three_maxima(&counts);
        for (b, members) in bins.iter().enumerate() {
            if !keep.contains(&Some(b)) {
                for &pi in members {
                    if let Some(i) = result[pi].take() {
                        taken[i] = false;
                    }
                }
            }
        }
    }
    result
}

/// Matches the map points of `keyframe` to the keypoints of `frame`, comparing only keypoints
/// under the same vocabulary node (`frame_index` is the frame's direct index): the nearest
/// keypoint within `TH_LOW` and under `ratio` × the second nearest, each frame keypoint taken
/// once, then (with `check_rotation`) only the three dominant relative rotations kept. Returns
/// `(frame keypoint, map point)` pairs.
pub fn search_by_bow(
    map: &Map,
    keyframe: &KeyFrame,
    frame: &Frame,
    frame_index: &FeatureVector,
    ratio: f32,
    check_rotation: bool,
) -> Vec<(usize, MapPointId)> {
    let mut matched: Vec<Option<MapPointId>> = vec![None; frame.len()];
    let mut bins: Vec<Vec<usize>> = vec![Vec::new(); HISTO_LENGTH];
    for (in_keyframe, in_frame) in keyframe.feature_vector().common(frame_index) {
        for &k in in_keyframe {
            let k = k as usize;
            let Some(point) = keyframe.point(k).filter(|p| map.point(*p).is_some()) else { continue };
            let descriptor = &keyframe.descriptors[k];
            let free = in_frame.iter().map(|&f| f as usize).filter(|&f| matched[f].is_none());
            let Some((f, best, second)) =
                nearest_two(descriptor, free.map(|f| (f, frame.features.descriptors[f])))
            else {
                continue;
            };
            if best <= TH_LOW && (best as f32) < ratio * second as f32 {
                matched[f] = Some(point);
                if check_rotation {
                    bins[rotation_bin(keyframe.features[k].angle_deg, frame.features.keypoints[f].angle_deg)]
                        .push(f);
                }
            }
        }
    }
    if check_rotation {
        let counts: [usize; HISTO_LENGTH] = std::array::from_fn(|b| bins[b].len());
        let keep = three_maxima(&counts);
        for (b, members) in bins.iter().enumerate() {
            if !keep.contains(&Some(b)) {
                for &f in members {
                    matched[f] = None;
                }
            }
        }
    }
    matched.into_iter().enumerate().filter_map(|(f, p)| p.map(|p| (f, p))).collect()
}
