//! Bundle adjustment speed on problems the size ORB-SLAM2's stereo KITTI runs produce: a local
//! window of 16 free and 10 fixed keyframes seeing 3000 points (two thirds stereo), a window of
//! 120 free keyframes as after a loop closure, and the motion-only BA of one frame with 600
//! matches.
#![allow(missing_docs)] // criterion_group! generates undocumented items

use bundle_adjust::ba::{BaObservation, Problem, solve_rejecting_outliers};
use bundle_adjust::pose::{Measurement, Observation, optimize_pose};
use criterion::{Criterion, criterion_group, criterion_main};
use geometry::nalgebra::{Point3, Translation3, UnitQuaternion, Vector2, Vector6};
use geometry::{Pinhole, Se3, se3_exp};

const BF: f64 = 386.1448;

fn camera() -> Pinhole {
    Pinhole { fx: 718.856, fy: 718.856, cx: 607.1928, cy: 185.2157 }
}

/// A car driving 1 m a frame down a street of points; every measurement gets ±0.5 px of noise
/// and every free pose a small error to remove.
fn local_window(poses: usize, fixed: usize, points: usize) -> Problem {
    let cam = camera();
    let mut seed = 7u64;
    let mut rand = move || {
        seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((seed >> 11) as f64 / (1u64 << 53) as f64) - 0.5
    };
    let truth: Vec<Se3> = (0..poses)
        .map(|k| {
            Se3::from_parts(
                Translation3::new(0.0, 0.0, k as f64),
                UnitQuaternion::from_euler_angles(0.0, 0.005 * k as f64, 0.0),
            )
            .inverse()
        })
        .collect();
    let positions: Vec<Point3<f64>> = (0..points)
        .map(|_| Point3::new(24.0 * rand(), 4.0 * rand() - 1.0, 8.0 + 40.0 * (rand() + 0.5)))
        .collect();
    let mut observations = Vec::new();
    for (k, pose) in truth.iter().enumerate() {
        for (j, x) in positions.iter().enumerate() {
            let p = pose * x;
            let Some(uv) = cam.project(&p) else { continue };
            if !(0.0..1241.0).contains(&uv.x) || !(0.0..376.0).contains(&uv.y) || p.z < 2.0 {
                continue;
            }
            // Each point is seen by the 4 keyframes after the one it appears in first.
            if (j + k) % 5 != 0 && (j + k) % 3 != 0 {
                continue;
            }
            let uv_noisy = Vector2::new(uv.x + rand(), uv.y + rand());
            let measurement = if j % 3 == 0 {
                Measurement::Mono(uv_noisy)
            } else {
                Measurement::Stereo { uv: uv_noisy, u_right: uv.x - BF / p.z + rand() }
            };
            observations.push(BaObservation { pose: k, point: j, measurement, information: 1.0 });
        }
    }
    let mut poses_start = truth;
    for (k, pose) in poses_start.iter_mut().enumerate().skip(fixed) {
        let e = 0.001 * (k as f64 + 1.0);
        *pose = se3_exp(&Vector6::new(e, -e, 0.5 * e, 10.0 * e, -5.0 * e, 8.0 * e)) * *pose;
    }
    Problem {
        fixed: (0..poses).map(|k| k < fixed).collect(),
        poses: poses_start,
        points: positions,
        active: vec![true; observations.len()],
        observations,
    }
}

/// ORB-SLAM2's local BA schedule on a copy of `window`: 5 robust iterations, outliers out, 10
/// more, on one thread and on two (the same result).
fn bench_window(c: &mut Criterion, name: &str, window: &Problem) {
    let cam = camera();
    for threads in [1, 2] {
        c.bench_function(&format!("{name}/{threads}_threads"), |b| {
            b.iter(|| {
                let mut problem = window.clone();
                solve_rejecting_outliers(&mut problem, &cam, BF, (5, 10), threads, &|| false)
            });
        });
    }
}

fn benches(c: &mut Criterion) {
    let cam = camera();
    let window = local_window(26, 10, 3000);
    bench_window(c, "ba/local_window_16_free_10_fixed_3000_points_5+10_iterations", &window);
    // After a loop closure the covisible window can hold over a hundred keyframes (140 on the
    // KITTI 06 replay); each point is still seen by a few neighbours, so the reduced camera
    // system is banded.
    bench_window(
        c,
        "ba/local_window_120_free_10_fixed_15000_points_5+10_iterations",
        &local_window(130, 10, 15000),
    );
    // Motion-only BA: 600 stereo matches of the last pose of the window.
    let last = window.poses.len() - 1;
    let observations: Vec<Observation> = window
        .observations
        .iter()
        .filter(|o| o.pose == last)
        .map(|o| Observation {
            point_in_world: window.points[o.point],
            measurement: o.measurement,
            information: 1.0,
        })
        .collect();
    let start = se3_exp(&Vector6::new(0.01, 0.0, 0.0, 0.0, 0.0, 0.3)) * window.poses[last];
    c.bench_function(&format!("ba/motion_only_{}_matches", observations.len()), |b| {
        b.iter(|| optimize_pose(&cam, BF, start, &observations));
    });
}

criterion_group!(ba, benches);
criterion_main!(ba);
