//! Trajectory files in the KITTI, TUM and EuRoC formats.
//!
//! - KITTI: one pose a line, 12 numbers, the row-major 3×4 `[R | t]` of `world_from_camera`; no
//!   timestamps (line `i` is frame `i`).
//! - TUM: `timestamp tx ty tz qx qy qz qw`, seconds and metres, `world_from_camera`.
//! - EuRoC: comma-separated `timestamp_ns, px, py, pz, qw, qx, qy, qz[, ...]` (the ground-truth CSV of
//!   `state_groundtruth_estimate0`, whose extra velocity and bias columns are ignored).

use std::fmt::Write as _;
use std::path::Path;
use std::str::FromStr;

use geometry::nalgebra::{Matrix3, Quaternion, Translation3, UnitQuaternion};
use geometry::{Se3, Trajectory, rotation_from_matrix};

use crate::text::{data_lines, parse_numbers, read_to_string};
use crate::{Error, Result, write_atomically};

/// The text formats a trajectory can be read from or written to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TrajectoryFormat {
    /// KITTI odometry poses: 12 numbers a line, no timestamps.
    Kitti,
    /// TUM RGB-D: `timestamp tx ty tz qx qy qz qw`.
    Tum,
    /// EuRoC CSV: `timestamp_ns,px,py,pz,qw,qx,qy,qz,...`.
    Euroc,
}

impl FromStr for TrajectoryFormat {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "kitti" => Ok(Self::Kitti),
            "tum" => Ok(Self::Tum),
            "euroc" => Ok(Self::Euroc),
            other => Err(format!("unknown trajectory format `{other}` (expected kitti, tum or euroc)")),
        }
    }
}

/// Guesses the format of a trajectory file from its first data line: commas mean EuRoC, 12 numbers
/// KITTI, 8 numbers TUM.
pub fn detect_trajectory_format(path: &Path) -> Result<TrajectoryFormat> {
    let content = read_to_string(path)?;
    let line = data_lines(&content).next().ok_or_else(|| Error::invalid(path, "no poses in the file"))?;
    if line.text.contains(',') {
        return Ok(TrajectoryFormat::Euroc);
    }
    match line.text.split_whitespace().count() {
        12 => Ok(TrajectoryFormat::Kitti),
        8 => Ok(TrajectoryFormat::Tum),
        n => Err(Error::parse(
            path,
            line.number,
            format!("{n} values: neither KITTI (12) nor TUM (8); name the format"),
        )),
    }
}

/// Reads a trajectory file; an empty file (no data line) is an error.
pub fn read_trajectory(path: &Path, format: TrajectoryFormat) -> Result<Trajectory> {
    let content = read_to_string(path)?;
    let mut timestamps = Vec::new();
    let mut poses = Vec::new();
    for line in data_lines(&content) {
        match format {
            TrajectoryFormat::Kitti => {
                let v = parse_numbers::<12>(&line, path, false, false)?;
                let m = Matrix3::new(v[0], v[1], v[2], v[4], v[5], v[6], v[8], v[9], v[10]);
                let rotation = rotation_from_matrix(&m)
                    .ok_or_else(|| Error::parse(path, line.number, "the 3×3 part is not a rotation"))?;
                poses.push(Se3::from_parts(Translation3::new(v[3], v[7], v[11]), rotation));
            }
            TrajectoryFormat::Tum | TrajectoryFormat::Euroc => {
                let euroc = format == TrajectoryFormat::Euroc;
                let v = parse_numbers::<8>(&line, path, euroc, euroc)?;
                let (stamp, q) = if euroc {
                    (v[0] * 1e-9, Quaternion::new(v[4], v[5], v[6], v[7]))
                } else {
                    (v[0], Quaternion::new(v[7], v[4], v[5], v[6]))
                };
                let norm = q.norm();
                if (norm - 1.0).abs() > 1e-2 {
                    return Err(Error::parse(
                        path,
                        line.number,
                        format!("quaternion norm is {norm:.6}, expected a unit quaternion"),
                    ));
                }
                timestamps.push(stamp);
                poses.push(Se3::from_parts(
                    Translation3::new(v[1], v[2], v[3]),
                    UnitQuaternion::from_quaternion(q),
                ));
            }
        }
    }
    if poses.is_empty() {
        return Err(Error::invalid(path, "no poses in the file"));
    }
    match format {
        TrajectoryFormat::Kitti => Ok(Trajectory::from_poses(poses)),
        TrajectoryFormat::Tum | TrajectoryFormat::Euroc => {
            Trajectory::from_stamped(timestamps, poses).map_err(|e| Error::invalid(path, e.to_string()))
        }
    }
}

/// Writes a trajectory atomically (temporary file, then rename).
///
/// TUM and EuRoC need timestamps; writing an unstamped trajectory in them is an error.
pub fn write_trajectory(path: &Path, trajectory: &Trajectory, format: TrajectoryFormat) -> Result<()> {
    let stamps = match (format, trajectory.timestamps_s()) {
        (TrajectoryFormat::Kitti, _) => None,
        (_, Some(stamps)) => Some(stamps),
        (_, None) => {
            return Err(Error::invalid(path, "this trajectory has no timestamps: write it in KITTI format"));
        }
    };
    let mut text = String::with_capacity(trajectory.len() * 128);
    if format == TrajectoryFormat::Euroc {
        text.push_str("#timestamp [ns],p_RS_R_x [m],p_RS_R_y [m],p_RS_R_z [m],q_RS_w [],q_RS_x [],q_RS_y [],q_RS_z []\n");
    }
    for (i, pose) in trajectory.poses().iter().enumerate() {
        let t = pose.translation.vector;
        let q = pose.rotation.quaternion();
        // `write!` into a String cannot fail.
        let _ = match format {
            TrajectoryFormat::Kitti => {
                let r = pose.rotation.to_rotation_matrix();
                let r = r.matrix();
                writeln!(
                    text,
                    "{:.9e} {:.9e} {:.9e} {:.9e} {:.9e} {:.9e} {:.9e} {:.9e} {:.9e} {:.9e} {:.9e} {:.9e}",
                    r[(0, 0)],
                    r[(0, 1)],
                    r[(0, 2)],
                    t.x,
                    r[(1, 0)],
                    r[(1, 1)],
                    r[(1, 2)],
                    t.y,
                    r[(2, 0)],
                    r[(2, 1)],
                    r[(2, 2)],
                    t.z,
                )
            }
            TrajectoryFormat::Tum => writeln!(
                text,
                "{:.9} {:.9} {:.9} {:.9} {:.9} {:.9} {:.9} {:.9}",
                stamps.map_or(0.0, |s| s[i]),
                t.x,
                t.y,
                t.z,
                q.i,
                q.j,
                q.k,
                q.w
            ),
            TrajectoryFormat::Euroc => writeln!(
                text,
                "{},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9}",
                (stamps.map_or(0.0, |s| s[i]) * 1e9).round() as i64,
                t.x,
                t.y,
                t.z,
                q.w,
                q.i,
                q.j,
                q.k
            ),
        };
    }
    write_atomically(path, text.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Trajectory {
        let poses = (0..4)
            .map(|i| {
                let f = i as f64;
                Se3::from_parts(
                    Translation3::new(f, -0.5 * f, 2.0 * f),
                    UnitQuaternion::from_euler_angles(0.1 * f, 0.2, -0.3 * f),
                )
            })
            .collect();
        Trajectory::from_stamped(vec![1.5, 1.6, 1.7, 1.8], poses).unwrap()
    }

    #[test]
    fn round_trips_in_every_format() {
        let dir = tempfile::tempdir().unwrap();
        let original = sample();
        for format in [TrajectoryFormat::Kitti, TrajectoryFormat::Tum, TrajectoryFormat::Euroc] {
            let path = dir.path().join("t.txt");
            write_trajectory(&path, &original, format).unwrap();
            let back = read_trajectory(&path, format).unwrap();
            assert_eq!(back.len(), original.len());
            for (a, b) in back.poses().iter().zip(original.poses()) {
                assert!((a.translation.vector - b.translation.vector).norm() < 1e-8, "{format:?}");
                assert!(a.rotation.angle_to(&b.rotation) < 1e-8, "{format:?}");
            }
            if format != TrajectoryFormat::Kitti {
                let (a, b) = (back.timestamps_s().unwrap(), original.timestamps_s().unwrap());
                assert!(a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-8), "{format:?}");
            }
        }
    }

    #[test]
    fn malformed_files_name_the_line() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.txt");
        let cases: [(&str, TrajectoryFormat, &str); 7] = [
            ("", TrajectoryFormat::Kitti, "no poses"),
            ("1 0 0 0 0 1 0 0 0 0 1\n", TrajectoryFormat::Kitti, ":1: expected 12 values, found 11"),
            ("1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 nan 0 1 0 0 0 0 1 0\n", TrajectoryFormat::Kitti, ":2: column 4"),
            ("2 0 0 0 0 1 0 0 0 0 1 0\n", TrajectoryFormat::Kitti, ":1: the 3×3 part is not a rotation"),
            (
                "# t x y z qx qy qz qw\n0 0 0 0 0 0 0 1\n1 0 0 0 0 0 0\n",
                TrajectoryFormat::Tum,
                ":3: expected 8",
            ),
            ("0 0 0 0 0 0 0 0\n", TrajectoryFormat::Tum, ":1: quaternion norm"),
            ("0 0 0 x 0 0 0 1\n", TrajectoryFormat::Tum, ":1: column 4: `x` is not a number"),
        ];
        for (content, format, needle) in cases {
            std::fs::write(&path, content).unwrap();
            let message = read_trajectory(&path, format).unwrap_err().to_string();
            assert!(message.contains("bad.txt"), "{message}");
            assert!(message.contains(needle), "{message} should contain {needle}");
        }
        let missing = read_trajectory(&dir.path().join("nope.txt"), TrajectoryFormat::Tum).unwrap_err();
        assert!(missing.to_string().contains("nope.txt"));
    }

    #[test]
    fn detects_formats() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.txt");
        for format in [TrajectoryFormat::Kitti, TrajectoryFormat::Tum, TrajectoryFormat::Euroc] {
            write_trajectory(&path, &sample(), format).unwrap();
            assert_eq!(detect_trajectory_format(&path).unwrap(), format);
        }
        std::fs::write(&path, "1 2 3\n").unwrap();
        assert!(detect_trajectory_format(&path).unwrap_err().to_string().contains(":1: 3 values"));
    }

    #[test]
    fn unstamped_trajectory_cannot_be_written_as_tum() {
        let dir = tempfile::tempdir().unwrap();
        let t = Trajectory::from_poses(sample().poses().to_vec());
        assert!(write_trajectory(&dir.path().join("t.txt"), &t, TrajectoryFormat::Tum).is_err());
        assert!(!dir.path().join("t.txt").exists());
    }
}
