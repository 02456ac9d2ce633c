//! `slam run --rerun FILE.rrd` (cargo feature `rerun`): the run as a recording for the Rerun
//! viewer (`rerun FILE.rrd`).
//!
//! Entities, all in the SLAM world (the first keyframe's camera frame: x right, y down,
//! z forward, metres; a monocular map's own scale), on the timelines `frame` (sequence index) and
//! `time` (capture time):
//! - `world/camera`: the frame's pose, with `world/camera/image` its pinhole (the left camera),
//!   the left image every [`IMAGE_EVERY`] frames (the file's own PNG bytes), and
//!   `world/camera/image/tracked` the keypoints tracking matched to map points (rectified pixels:
//!   on an unrectified EuRoC image they sit slightly off);
//! - `world/trajectory`: the frames' camera centres so far, as tracking placed them;
//! - `world/map/points` (coloured by how many keyframes observe each, grey for two up to yellow
//!   for ten or more) and `world/map/keyframes` (their centres), after every keyframe;
//! - `world/map/loops`: a segment between the two keyframes of each loop detected;
//! - at the end, static: `world/final_trajectory` (the run's trajectory after every
//!   correction) and `world/ground_truth` (moved into the SLAM world by the inverse of the
//!   evaluation's alignment), when the sequence has one.

use std::path::Path;

use anyhow::{Context, Result};
use slam::dataset_io::Sequence;
use slam::geometry::nalgebra::Point3;
use slam::geometry::{Alignment, Se3, Trajectory};
use slam::system::{FrameReport, FrameView, SequenceSetup};

/// The image is logged on every this many frames (a KITTI PNG is 200–300 kB).
pub(crate) const IMAGE_EVERY: usize = 5;

/// A recording being written.
pub(crate) struct Recording {
    rec: rerun::RecordingStream,
    trail: Vec<[f32; 3]>,
    loops: Vec<[[f32; 3]; 2]>,
}

fn point(p: &Point3<f64>) -> [f32; 3] {
    [p.x as f32, p.y as f32, p.z as f32]
}

fn centre(camera_from_world: &Se3) -> [f32; 3] {
    let t = camera_from_world.inverse().translation.vector;
    [t.x as f32, t.y as f32, t.z as f32]
}

/// Grey for points seen by two keyframes, through orange, to yellow for ten or more.
fn observation_colour(observations: usize) -> rerun::Color {
    let t = (observations.saturating_sub(2) as f32 / 8.0).min(1.0);
    let lerp = |a: f32, b: f32| (a + (b - a) * t) as u8;
    rerun::Color::from_rgb(lerp(150.0, 255.0), lerp(150.0, 220.0), lerp(150.0, 40.0))
}

impl Recording {
    /// Starts a recording into `path` for a run over `sequence` with `setup`'s camera.
    pub(crate) fn create(path: &Path, setup: &SequenceSetup) -> Result<Self> {
        let rec = rerun::RecordingStreamBuilder::new("dataflow-orb-slam")
            .save(path)
            .with_context(|| format!("creating the Rerun recording {}", path.display()))?;
        let camera = setup.camera.rig.camera;
        let (w, h) = setup.camera.size;
        rec.log_static("world", &rerun::ViewCoordinates::RDF())?;
        rec.log_static(
            "world/camera/image",
            &rerun::Pinhole::from_focal_length_and_resolution(
                [camera.fx as f32, camera.fy as f32],
                [w as f32, h as f32],
            )
            .with_principal_point([camera.cx as f32, camera.cy as f32]),
        )?;
        Ok(Self { rec, trail: Vec::new(), loops: Vec::new() })
    }

    /// Logs one frame as the run reports it.
    pub(crate) fn frame(
        &mut self,
        sequence: &Sequence,
        report: &FrameReport,
        view: &FrameView<'_>,
    ) -> Result<()> {
        let rec = &self.rec;
        rec.set_time_sequence("frame", report.index as i64);
        rec.set_duration_secs("time", report.timestamp_s);
        if let Some(pose) = &report.camera_from_world {
            let world_from_camera = pose.inverse();
            let (t, q) = (world_from_camera.translation.vector, world_from_camera.rotation.coords);
            rec.log(
                "world/camera",
                &rerun::Transform3D::from_translation_rotation(
                    [t.x as f32, t.y as f32, t.z as f32],
                    rerun::Quaternion::from_xyzw([q.x as f32, q.y as f32, q.z as f32, q.w as f32]),
                ),
            )?;
            self.trail.push(centre(pose));
            // The whole trail again on every 10th frame (a line strip is replaced, not extended).
            if self.trail.len() % 10 == 1 {
                rec.log("world/trajectory", &rerun::LineStrips3D::new([self.trail.clone()]))?;
            }
        }
        if report.index.is_multiple_of(IMAGE_EVERY)
            && let Some(record) = sequence.frames().get(report.index)
            && let Ok(image) = rerun::EncodedImage::from_file(&record.left)
        {
            rec.log("world/camera/image", &image)?;
        }
        rec.log(
            "world/camera/image/tracked",
            &rerun::Points2D::new(view.matches.iter().map(|(xy, _)| *xy))
                .with_colors([rerun::Color::from_rgb(40, 220, 80)])
                .with_radii([2.0]),
        )?;
        let closed: Vec<_> = report.keyframes.iter().filter_map(|k| k.loop_closure.as_ref()).collect();
        if !closed.is_empty() {
            let map = view.map.read();
            for l in closed {
                if let (Some(a), Some(b)) = (map.keyframe(l.current), map.keyframe(l.matched)) {
                    self.loops.push([centre(&a.camera_from_world), centre(&b.camera_from_world)]);
                }
            }
            drop(map);
            rec.log(
                "world/map/loops",
                &rerun::LineStrips3D::new(self.loops.iter().map(|s| s.to_vec()))
                    .with_colors([rerun::Color::from_rgb(230, 40, 40)]),
            )?;
        }
        if report.new_keyframe {
            let map = view.map.read();
            let (positions, colours): (Vec<[f32; 3]>, Vec<rerun::Color>) = map
                .point_ids()
                .filter_map(|p| map.point(p))
                .map(|p| (point(&p.position), observation_colour(p.observations().len())))
                .unzip();
            let keyframes: Vec<[f32; 3]> = map
                .keyframe_ids()
                .filter_map(|k| map.keyframe(k))
                .map(|k| centre(&k.camera_from_world))
                .collect();
            drop(map);
            rec.log(
                "world/map/points",
                &rerun::Points3D::new(positions).with_colors(colours).with_radii([0.03]),
            )?;
            rec.log(
                "world/map/keyframes",
                &rerun::Points3D::new(keyframes)
                    .with_colors([rerun::Color::from_rgb(60, 120, 255)])
                    .with_radii([0.15]),
            )?;
        }
        Ok(())
    }

    /// Logs the final trajectory and the ground truth (static), and flushes the file.
    pub(crate) fn finish(
        self,
        estimate: &Trajectory,
        ground_truth: Option<(&Trajectory, &Alignment)>,
    ) -> Result<()> {
        let strip = |t: &Trajectory, map: &dyn Fn(Point3<f64>) -> Point3<f64>| -> Vec<[f32; 3]> {
            t.positions().iter().map(|p| point(&map(*p))).collect()
        };
        self.rec.log_static(
            "world/final_trajectory",
            &rerun::LineStrips3D::new([strip(estimate, &|p| p)])
                .with_colors([rerun::Color::from_rgb(31, 119, 180)]),
        )?;
        if let Some((truth, alignment)) = ground_truth {
            let into_world = alignment.inverse();
            self.rec.log_static(
                "world/ground_truth",
                &rerun::LineStrips3D::new([strip(truth, &|p| into_world.transform_point(&p))])
                    .with_colors([rerun::Color::from_rgb(110, 110, 110)]),
            )?;
        }
        self.rec.flush_blocking().context("writing the Rerun recording")?;
        Ok(())
    }
}
