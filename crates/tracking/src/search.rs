//! Guided matching by projection, as ORB-SLAM2's `ORBmatcher::SearchByProjection`: points with a
//! known position are projected into a frame with a predicted pose, and each takes the best
//! keypoint near its projection (descriptor distance, ratio test, rotation consistency).

use geometry::Se3;
use geometry::nalgebra::Point3;
use orb_features::matching::{HISTO_LENGTH, TH_HIGH, nearest_two, rotation_bin, three_maxima};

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
    let SearchParams { radius_factor, ratio, check_rotation } = params;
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
        if best > TH_HIGH || ratio.is_some_and(|r| second != u32::MAX && best as f32 > r * second as f32) {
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
