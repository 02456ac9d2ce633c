//! EuRoC MAV: `mav0/camN/{data.csv,sensor.yaml,data/*.png}` and
//! `mav0/state_groundtruth_estimate0/data.csv`.

use std::path::{Path, PathBuf};

use geometry::nalgebra::{Matrix3, Matrix4, Translation3};
use geometry::{Se3, Trajectory, rotation_from_matrix};

use crate::sequence::{Calibration, FrameRecord};
use crate::text::{data_lines, read_to_string};
use crate::trajectory_io::{TrajectoryFormat, read_trajectory};
use crate::yaml::YamlFile;
use crate::{Error, Result};

/// One EuRoC camera as its `sensor.yaml` describes it (raw, unrectified).
#[derive(Clone, Debug, PartialEq)]
pub struct EurocCamera {
    /// `fu fv cu cv`, pixels.
    pub intrinsics: [f64; 4],
    /// Radial-tangential `k1 k2 p1 p2`.
    pub distortion: [f64; 4],
    /// `(width, height)`, pixels.
    pub resolution: (u32, u32),
    /// Frame rate, Hz.
    pub rate_hz: f64,
    /// `T_BS`: the camera (sensor) pose in the body (IMU) frame, `body_from_camera`.
    pub body_from_camera: Se3,
}

/// The cameras of an EuRoC recording.
#[derive(Clone, Debug, PartialEq)]
pub struct EurocCalibration {
    /// `cam0`, the left camera.
    pub left: EurocCamera,
    /// `cam1`, the right camera, when the recording has it.
    pub right: Option<EurocCamera>,
}

impl EurocCamera {
    /// Reads a camera `sensor.yaml`.
    pub fn read(path: &Path) -> Result<Self> {
        let file = YamlFile::read(path)?;
        let vector = |key: &str, n: usize| -> Result<Vec<f64>> {
            let node =
                file.get(key).ok_or_else(|| Error::invalid(path, format!("missing required key `{key}`")))?;
            let (_, _, data) = file.matrix(node, key)?;
            if data.len() != n {
                return Err(Error::parse(
                    path,
                    node.line,
                    format!("`{key}` needs {n} values, has {}", data.len()),
                ));
            }
            Ok(data)
        };
        let intrinsics = vector("intrinsics", 4)?;
        let distortion = vector("distortion_coefficients", 4)?;
        let resolution = vector("resolution", 2)?;
        let t = vector("T_BS", 16)?;
        let m = Matrix4::from_row_slice(&t);
        let rotation = rotation_from_matrix(&Matrix3::from(m.fixed_view::<3, 3>(0, 0)))
            .ok_or_else(|| Error::invalid(path, "T_BS is not a rigid transform"))?;
        if resolution.iter().any(|&v| v < 1.0 || v.fract() != 0.0 || v > 1e5) {
            return Err(Error::invalid(path, "`resolution` must be two positive integers"));
        }
        Ok(Self {
            intrinsics: [intrinsics[0], intrinsics[1], intrinsics[2], intrinsics[3]],
            distortion: [distortion[0], distortion[1], distortion[2], distortion[3]],
            resolution: (resolution[0] as u32, resolution[1] as u32),
            rate_hz: file.optional_number("rate_hz")?.unwrap_or(20.0),
            body_from_camera: Se3::from_parts(Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]), rotation),
        })
    }
}

/// Turns a trajectory of the body (IMU) frame into one of a camera: `world_from_camera =
/// world_from_body · body_from_camera`.
pub fn camera_trajectory(world_from_body: &Trajectory, body_from_camera: &Se3) -> Trajectory {
    let poses = world_from_body.poses().iter().map(|p| p * body_from_camera).collect();
    match world_from_body.timestamps_s() {
        Some(t) => {
            Trajectory::from_stamped(t.to_vec(), poses).unwrap_or_else(|_| unreachable!("same lengths"))
        }
        None => Trajectory::from_poses(poses),
    }
}

/// The `(timestamp_ns, image path)` rows of a camera's `data.csv`.
fn read_image_list(camera_dir: &Path) -> Result<Vec<(u64, PathBuf)>> {
    let path = camera_dir.join("data.csv");
    let content = read_to_string(&path)?;
    let mut rows = Vec::new();
    for line in data_lines(&content) {
        let Some((stamp, name)) = line.text.split_once(',') else {
            return Err(Error::parse(&path, line.number, "expected `timestamp,filename`"));
        };
        let stamp: u64 = stamp.trim().parse().map_err(|_| {
            Error::parse(&path, line.number, format!("`{}` is not a nanosecond timestamp", stamp.trim()))
        })?;
        if rows.last().is_some_and(|&(previous, _)| stamp <= previous) {
            return Err(Error::parse(&path, line.number, "timestamps must increase"));
        }
        rows.push((stamp, camera_dir.join("data").join(name.trim())));
    }
    if rows.is_empty() {
        return Err(Error::invalid(&path, "no images listed"));
    }
    Ok(rows)
}

pub(crate) fn open(root: &Path) -> Result<(Vec<FrameRecord>, Calibration, Option<Trajectory>)> {
    let mav = if root.join("mav0").is_dir() { root.join("mav0") } else { root.to_path_buf() };
    let left_dir = mav.join("cam0");
    let right_dir = mav.join("cam1");
    let left = EurocCamera::read(&left_dir.join("sensor.yaml"))?;
    let right_cam =
        if right_dir.is_dir() { Some(EurocCamera::read(&right_dir.join("sensor.yaml"))?) } else { None };
    let right_images = if right_cam.is_some() { read_image_list(&right_dir)? } else { Vec::new() };
    let frames = read_image_list(&left_dir)?
        .into_iter()
        .enumerate()
        .map(|(index, (stamp, left_path))| FrameRecord {
            index,
            timestamp_s: stamp as f64 * 1e-9,
            right: right_cam.as_ref().map(|_| {
                right_images
                    .binary_search_by_key(&stamp, |&(s, _)| s)
                    .map(|i| right_images[i].1.clone())
                    .unwrap_or_else(|_| right_dir.join("data").join(format!("{stamp}.png")))
            }),
            left: left_path,
            depth: None,
        })
        .collect();
    let gt_path = mav.join("state_groundtruth_estimate0").join("data.csv");
    let ground_truth = if gt_path.is_file() {
        let body = read_trajectory(&gt_path, TrajectoryFormat::Euroc)?;
        Some(camera_trajectory(&body, &left.body_from_camera))
    } else {
        None
    };
    Ok((frames, Calibration::Euroc(EurocCalibration { left, right: right_cam }), ground_truth))
}
