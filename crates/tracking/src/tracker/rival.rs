//! A second rigid motion among one frame's matches, and which of the two is the world's.
//!
//! When tracking has no motion to predict from (the frames after a map starts or a
//! relocalization, or after a prediction that failed), the pose is optimized from the last one,
//! and a rigid object that keeps pace with the camera — a bus in the next lane — agrees with
//! "the camera stood still". Where such an object holds more of the matches than the street
//! does, that optimization follows the object, and every later frame with it. Counting matches
//! cannot tell the two motions apart; where they are in the image can: an object is compact, the
//! world is all around. So the matches the first pose leaves unexplained are searched for a
//! second motion (EPnP in RANSAC), and of the two the one whose own matches (those the other
//! does not explain) fall into more cells of the image is taken for the world's — the bucketing
//! that visual odometry uses so that one textured region cannot outvote the rest of the view.

use bundle_adjust::pose::{Observation, explains, optimize_pose};
use geometry::Se3;
use geometry::nalgebra::Point3;
use geometry::pnp::{PnpRansac, RansacParams};

use crate::frame::Frame;

/// Coverage is counted in square cells of this fraction of the image height.
const CELLS_PER_HEIGHT: f32 = 4.0;
/// Matches a second motion must explain that the first does not, to be weighed at all.
const MIN_OWN_MATCHES: usize = 10;
/// Rounds of re-optimizing the second motion on every match it explains.
const GROWTH_ROUNDS: usize = 3;

/// The other motion, when one is found and its own matches cover more of the image than the
/// first pose's own: its pose (`camera_from_world`) and the indices of the `matched` pairs it
/// explains. `matched` holds `(keypoint index, point in world)`; `first` is the pose optimized
/// from the prediction; `seed` fixes RANSAC's draws.
pub(crate) fn rival_motion(
    frame: &Frame,
    matched: &[(usize, Point3<f64>)],
    first: &Se3,
    seed: u64,
) -> Option<(Se3, Vec<usize>)> {
    let observations: Vec<Observation> = matched.iter().map(|&(i, p)| frame.observation(i, p)).collect();
    let by_first = explained(frame, &observations, first);
    let (second, by_second) = second_motion(frame, matched, &observations, &by_first, seed)?;
    let own =
        |a: &[bool], b: &[bool]| -> Vec<usize> { (0..matched.len()).filter(|&j| a[j] && !b[j]).collect() };
    let (first_own, second_own) = (own(&by_first, &by_second), own(&by_second, &by_first));
    let wins = second_own.len() >= MIN_OWN_MATCHES
        && coverage(frame, matched, &second_own) > coverage(frame, matched, &first_own);
    wins.then(|| (second, (0..matched.len()).filter(|&j| by_second[j]).collect()))
}

/// Which `observations` the pose `camera_from_world` explains.
fn explained(frame: &Frame, observations: &[Observation], camera_from_world: &Se3) -> Vec<bool> {
    let bf = frame.setup.rig.bf();
    observations.iter().map(|o| explains(frame.camera(), bf, camera_from_world, o)).collect()
}

/// A rigid motion among the matches the first pose does not explain (`by_first` false): EPnP in
/// RANSAC on them, then optimized on every match it explains; with which those are.
fn second_motion(
    frame: &Frame,
    matched: &[(usize, Point3<f64>)],
    observations: &[Observation],
    by_first: &[bool],
    seed: u64,
) -> Option<(Se3, Vec<bool>)> {
    let (camera, bf) = (*frame.camera(), frame.setup.rig.bf());
    let rest: Vec<usize> = (0..matched.len()).filter(|&j| !by_first[j]).collect();
    if rest.len() < MIN_OWN_MATCHES {
        return None;
    }
    let data = rest.iter().map(|&j| frame.correspondence(matched[j].0, matched[j].1)).collect();
    let mut ransac = PnpRansac::new(camera, data, RansacParams::default(), seed);
    let found = loop {
        if let Some(found) = ransac.iterate(5) {
            break found;
        }
        if ransac.exhausted() {
            return None;
        }
    };
    let seeds: Vec<Observation> =
        rest.iter().zip(&found.inliers).filter(|(_, ok)| **ok).map(|(&j, _)| observations[j]).collect();
    let mut second = optimize_pose(&camera, bf, found.camera_from_world, &seeds).camera_from_world;
    // Grown from RANSAC's few inliers to all the matches it explains: a rotation fitted to a few
    // near points misses the far ones by pixels.
    let mut by_second = explained(frame, observations, &second);
    for _ in 0..GROWTH_ROUNDS {
        let chosen: Vec<Observation> =
            observations.iter().zip(&by_second).filter(|(_, ok)| **ok).map(|(o, _)| *o).collect();
        second = optimize_pose(&camera, bf, second, &chosen).camera_from_world;
        by_second = explained(frame, observations, &second);
    }
    Some((second, by_second))
}

/// How many cells of the image (squares a quarter of its height) hold one of `chosen` matches.
fn coverage(frame: &Frame, matched: &[(usize, Point3<f64>)], chosen: &[usize]) -> usize {
    let side = frame.setup.size.1 as f32 / CELLS_PER_HEIGHT;
    let mut cells: Vec<(i32, i32)> = chosen
        .iter()
        .map(|&j| {
            let kp = &frame.features.keypoints[matched[j].0];
            ((kp.x / side).floor() as i32, (kp.y / side).floor() as i32)
        })
        .collect();
    cells.sort_unstable();
    cells.dedup();
    cells.len()
}

#[cfg(test)]
mod tests {
    use geometry::nalgebra::{Translation3, UnitQuaternion};
    use geometry::{Pinhole, StereoRig};
    use orb_features::{Features, Keypoint};

    use super::*;
    use crate::frame::CameraSetup;

    const SIZE: (usize, usize) = (1241, 376);

    fn camera() -> Pinhole {
        Pinhole { fx: 718.856, fy: 718.856, cx: 607.1928, cy: 185.2157 }
    }

    /// The camera's motion between the two frames: 1.2 m forward and a slight turn
    /// (`camera_from_world` of the second frame; the first is the world's origin).
    fn moved() -> Se3 {
        let forward = Se3::from_parts(
            Translation3::new(0.0, 0.0, 1.2),
            UnitQuaternion::from_euler_angles(0.0, 0.02, 0.0),
        );
        forward.inverse()
    }

    /// Points seen from the first camera at pixels of a `columns × rows` grid over the
    /// `u`, `v` ranges, at `depth(k)` metres.
    fn points(
        u: (f64, f64),
        v: (f64, f64),
        columns: usize,
        rows: usize,
        depth: impl Fn(usize) -> f64,
    ) -> Vec<Point3<f64>> {
        let c = camera();
        (0..columns * rows)
            .map(|k| {
                let (i, j) = ((k % columns) as f64, (k / columns) as f64);
                let pu = u.0 + (u.1 - u.0) * (i + 0.5) / columns as f64;
                let pv = v.0 + (v.1 - v.0) * (j + 0.5) / rows as f64;
                c.unproject(pu, pv, depth(k))
            })
            .collect()
    }

    /// The second frame: each point's keypoint where `pose` (its own motion's) puts it, with a
    /// fraction of a pixel of deterministic noise; and the `(keypoint, point)` matches.
    fn frame_of(groups: &[(&[Point3<f64>], Se3)]) -> (Frame, Vec<(usize, Point3<f64>)>) {
        let c = camera();
        let mut keypoints = Vec::new();
        let mut matched = Vec::new();
        for (points, pose) in groups {
            for p in *points {
                let q = pose * p;
                let n = keypoints.len() as f64;
                let (x, y) = (
                    c.fx * q.x / q.z + c.cx + 0.3 * (n * 1.7).sin(),
                    c.fy * q.y / q.z + c.cy + 0.3 * (n * 2.3).cos(),
                );
                matched.push((keypoints.len(), *p));
                keypoints.push(Keypoint {
                    x: x as f32,
                    y: y as f32,
                    octave: 0,
                    angle_deg: 0.0,
                    response: 1.0,
                    size: 31.0,
                });
            }
        }
        let descriptors = vec![[0u8; 32]; keypoints.len()];
        let setup =
            CameraSetup { rig: StereoRig { camera: c, baseline_m: 0.54 }, close_depth_m: 21.6, size: SIZE };
        (Frame::monocular(1, 0.1, Features { keypoints, descriptors }, &[1.0], setup), matched)
    }

    fn optimized_from(frame: &Frame, matched: &[(usize, Point3<f64>)], pose: Se3) -> Se3 {
        let observations: Vec<Observation> = matched.iter().map(|&(i, p)| frame.observation(i, p)).collect();
        optimize_pose(frame.camera(), frame.setup.rig.bf(), pose, &observations).camera_from_world
    }

    /// The street all around the view, at 8–40 m, moved past by the camera; a vehicle that keeps
    /// pace with it, in one patch of the image at 4 m, with more matches than the street.
    fn street_and_vehicle(
        street_columns: usize,
        vehicle_columns: usize,
    ) -> (Vec<Point3<f64>>, Vec<Point3<f64>>) {
        let street = points((40.0, 1200.0), (20.0, 360.0), street_columns, 3, |k| 8.0 + (k * 7 % 33) as f64);
        let vehicle =
            points((760.0, 1000.0), (200.0, 340.0), vehicle_columns, 5, |k| 4.0 + 0.05 * (k % 4) as f64);
        (street, vehicle)
    }

    #[test]
    fn a_vehicle_keeping_pace_outvotes_the_street_in_matches_but_not_in_the_image() {
        let (street, vehicle) = street_and_vehicle(8, 8);
        let (frame, matched) = frame_of(&[(&street, moved()), (&vehicle, Se3::identity())]);
        // From the last pose, the optimization follows the vehicle's 40 matches (the street has 24).
        let first = optimized_from(&frame, &matched, Se3::identity());
        assert!(first.translation.vector.norm() < 0.05, "the first pose stands still: {first:?}");
        let (second, explained) = rival_motion(&frame, &matched, &first, 7).expect("the street's motion");
        let error = (second.inverse().translation.vector - moved().inverse().translation.vector).norm();
        assert!(error < 0.05, "the street's motion, {error} m off");
        assert!((0..street.len()).all(|j| explained.contains(&j)), "it explains every street match");
        assert!(explained.iter().all(|&j| j < street.len()), "and none of the vehicle's");
    }

    #[test]
    fn a_compact_second_motion_leaves_the_world_as_it_is() {
        // The street holds the most matches and the vehicle's motion is the second (15 matches):
        // it covers less of the image, so the first pose stays.
        let (street, vehicle) = street_and_vehicle(16, 3);
        let (frame, matched) = frame_of(&[(&street, moved()), (&vehicle, Se3::identity())]);
        let first = optimized_from(&frame, &matched, moved());
        assert!(
            (first.translation.vector - moved().translation.vector).norm() < 0.05,
            "{first:?} vs {:?}",
            moved()
        );
        let observations: Vec<Observation> = matched.iter().map(|&(i, p)| frame.observation(i, p)).collect();
        let by_first = explained(&frame, &observations, &first);
        assert_eq!(by_first, (0..matched.len()).map(|j| j < street.len()).collect::<Vec<_>>());
        let (vehicle_motion, _) = second_motion(&frame, &matched, &observations, &by_first, 7)
            .expect("the vehicle's motion is found");
        assert!(vehicle_motion.translation.vector.norm() < 0.05, "{vehicle_motion:?}");
        assert_eq!(rival_motion(&frame, &matched, &first, 7), None, "and loses by the cells it covers");
    }

    #[test]
    fn one_motion_has_no_rival() {
        let (street, _) = street_and_vehicle(16, 0);
        let (frame, matched) = frame_of(&[(&street, moved())]);
        let first = optimized_from(&frame, &matched, moved());
        assert_eq!(rival_motion(&frame, &matched, &first, 7), None);
    }
}
