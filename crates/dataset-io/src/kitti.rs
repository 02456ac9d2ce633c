//! KITTI odometry: `sequences/NN/{image_0,image_1,calib.txt,times.txt}` and `poses/NN.txt`.

use std::path::{Path, PathBuf};

use geometry::Trajectory;

use crate::sequence::{Calibration, FrameRecord};
use crate::text::{data_lines, parse_f64, read_to_string};
use crate::trajectory_io::{TrajectoryFormat, read_trajectory};
use crate::{Error, Result};

/// The projection matrices of `calib.txt`, row-major 3×4, in the rectified frame of camera 0.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct KittiCalibration {
    /// `P0`..`P3`: left gray, right gray, left colour, right colour; `P0` and `P1` are required.
    pub projections: [Option<[f64; 12]>; 4],
    /// `Tr`: Velodyne to camera 0, when present.
    pub velodyne_to_camera: Option<[f64; 12]>,
}

impl KittiCalibration {
    /// Reads `calib.txt`: lines `P0: 12 numbers`, `P1: ...`, optionally `P2`, `P3`, `Tr`; other keys
    /// are ignored.
    pub fn read(path: &Path) -> Result<Self> {
        let content = read_to_string(path)?;
        let mut calibration = Self::default();
        for line in data_lines(&content) {
            let (key, rest) = line
                .text
                .split_once(':')
                .ok_or_else(|| Error::parse(path, line.number, "expected `KEY: values`"))?;
            let slot = match key.trim() {
                "P0" => &mut calibration.projections[0],
                "P1" => &mut calibration.projections[1],
                "P2" => &mut calibration.projections[2],
                "P3" => &mut calibration.projections[3],
                "Tr" => &mut calibration.velodyne_to_camera,
                _ => continue,
            };
            let tokens: Vec<&str> = rest.split_whitespace().collect();
            if tokens.len() != 12 {
                return Err(Error::parse(
                    path,
                    line.number,
                    format!("expected 12 values, found {}", tokens.len()),
                ));
            }
            let mut values = [0.0; 12];
            for (i, (v, t)) in values.iter_mut().zip(&tokens).enumerate() {
                *v = parse_f64(t, path, line.number, i + 1)?;
            }
            *slot = Some(values);
        }
        let [Some(p0), Some(p1), ..] = calibration.projections else {
            return Err(Error::invalid(path, "P0 and P1 are required"));
        };
        if p0[0] <= 0.0 || p0[5] <= 0.0 || p1[0] <= 0.0 {
            return Err(Error::invalid(path, "P0 and P1 must have positive focal lengths"));
        }
        Ok(calibration)
    }

    fn p0(&self) -> [f64; 12] {
        self.projections[0].unwrap_or_default()
    }

    /// Intrinsics `(fx, fy, cx, cy)` of the rectified left camera, pixels.
    pub fn intrinsics(&self) -> (f64, f64, f64, f64) {
        let p = self.p0();
        (p[0], p[5], p[2], p[6])
    }

    /// Distance between the left and right gray cameras, metres.
    pub fn baseline_m(&self) -> f64 {
        let p1 = self.projections[1].unwrap_or_default();
        (self.p0()[3] - p1[3]) / p1[0]
    }
}

/// Reads a KITTI `times.txt`: one timestamp (seconds) per line, in file order. A timestamp that
/// is not after the one before (a duplicate, frames out of order) is kept where it is; the
/// opened sequence reports it ([`crate::Sequence::warnings`]).
pub fn read_timestamps(path: &Path) -> Result<Vec<f64>> {
    let content = read_to_string(path)?;
    let mut times = Vec::new();
    for line in data_lines(&content) {
        let mut tokens = line.text.split_whitespace();
        let (Some(token), None) = (tokens.next(), tokens.next()) else {
            return Err(Error::parse(path, line.number, "expected one timestamp"));
        };
        times.push(parse_f64(token, path, line.number, 1)?);
    }
    if times.is_empty() {
        return Err(Error::invalid(path, "no timestamps in the file"));
    }
    Ok(times)
}

fn frame_index(name: &std::ffi::OsStr) -> Option<usize> {
    let name = name.to_str()?;
    let stem = name.strip_suffix(".png")?;
    (stem.len() == 6 && stem.bytes().all(|b| b.is_ascii_digit())).then(|| stem.parse().ok())?
}

/// Where the ground truth of a sequence folder is: `poses.txt` inside it (the layout `synth` writes),
/// or KITTI's own `../../poses/NN.txt` beside `sequences/`.
fn ground_truth_path(root: &Path) -> Option<PathBuf> {
    let inside = root.join("poses.txt");
    if inside.is_file() {
        return Some(inside);
    }
    let name = root.file_name()?.to_str()?;
    let beside = root.parent()?.parent()?.join("poses").join(format!("{name}.txt"));
    beside.is_file().then_some(beside)
}

pub(crate) fn open(root: &Path) -> Result<(Vec<FrameRecord>, Calibration, Option<Trajectory>)> {
    let calibration = KittiCalibration::read(&root.join("calib.txt"))?;
    let times_path = root.join("times.txt");
    let times = read_timestamps(&times_path)?;
    let left_dir = root.join("image_0");
    let entries = std::fs::read_dir(&left_dir).map_err(|e| Error::io(&left_dir, e))?;
    let mut last = None;
    for entry in entries {
        let entry = entry.map_err(|e| Error::io(&left_dir, e))?;
        if let Some(i) = frame_index(&entry.file_name()) {
            last = last.max(Some(i));
        }
    }
    let Some(last) = last else {
        return Err(Error::invalid(&left_dir, "no 000000.png-style images"));
    };
    if last >= times.len() {
        return Err(Error::invalid(
            &times_path,
            format!("{} timestamps, but image_0 holds image {last:06}.png", times.len()),
        ));
    }
    let right_dir = root.join("image_1");
    let has_right = right_dir.is_dir();
    let frames = (0..=last)
        .map(|index| FrameRecord {
            index,
            timestamp_s: times[index],
            left: left_dir.join(format!("{index:06}.png")),
            right: has_right.then(|| right_dir.join(format!("{index:06}.png"))),
            depth: None,
        })
        .collect();
    let ground_truth = match ground_truth_path(root) {
        None => None,
        Some(path) => {
            let poses = read_trajectory(&path, TrajectoryFormat::Kitti)?;
            if poses.len() != times.len() {
                return Err(Error::invalid(
                    &path,
                    format!(
                        "{} poses for the {} lines of {}",
                        poses.len(),
                        times.len(),
                        times_path.display()
                    ),
                ));
            }
            Some(poses.with_timestamps(times).map_err(|e| Error::invalid(&path, e.to_string()))?)
        }
    };
    Ok((frames, Calibration::Kitti(calibration), ground_truth))
}
