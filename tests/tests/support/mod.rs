//! What the whole-system test files share: synthetic sequences rendered once, the built-in
//! vocabulary, the default configuration, running a folder, scoring a run, and damaged copies.
#![allow(dead_code, reason = "each test file uses a part of it")]

use std::path::{Path, PathBuf};
use std::sync::{Arc, OnceLock};

use dataset_io::{DatasetFormat, Sequence, Settings};
use geometry::Trajectory;
use metrics::{AlignMode, Delta, EvalOptions, Evaluation, evaluate};
use slam::loop_closing::Vocabulary;
use slam::synth::builtin_trajectory;
use slam::synth::{Layout, SynthConfig, cached_sequence};
use slam::system::{Mode, RunReport, SequenceSetup, SystemConfig, run_sequence};
use slam::tracking::tracker::TrackingState;

/// Renders (once, cached under the target folder) a synthetic sequence along `poses`.
pub(crate) fn synthetic(poses: Vec<geometry::Se3>, layout: Layout) -> PathBuf {
    let mut config = SynthConfig::kitti_like(0, 1);
    config.trajectory = poses;
    let cache = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("synth-cache");
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    cached_sequence(&cache, &config, layout, threads, &|_| {}).expect("render the sequence").0
}

/// The built-in vocabulary (trained once, cached under the target folder), as `slam run` uses it.
pub(crate) fn vocabulary() -> Arc<Vocabulary> {
    static VOCABULARY: OnceLock<Arc<Vocabulary>> = OnceLock::new();
    Arc::clone(VOCABULARY.get_or_init(|| {
        let cache = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("synth-cache");
        let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
        Arc::new(slam::vocabulary::builtin(&cache, threads, &|_| {}).expect("built-in vocabulary").0)
    }))
}

pub(crate) fn config(mode: Mode, pipeline: bool, max_frames: Option<usize>) -> SystemConfig {
    SystemConfig { mode, pipeline, max_frames, vocabulary: Some(vocabulary()), ..SystemConfig::default() }
}

pub(crate) fn run(
    dir: &std::path::Path,
    format: DatasetFormat,
    mode: Mode,
    pipeline: bool,
    max_frames: Option<usize>,
) -> (Arc<Sequence>, RunReport) {
    run_with(dir, format, &config(mode, pipeline, max_frames))
}

pub(crate) fn run_with(
    dir: &std::path::Path,
    format: DatasetFormat,
    config: &SystemConfig,
) -> (Arc<Sequence>, RunReport) {
    let sequence = Arc::new(Sequence::open(dir, format).expect("open the sequence"));
    let settings = Settings::read(&dir.join("settings.yaml")).ok();
    let setup = SequenceSetup::new(&sequence, settings.as_ref(), config.mode).expect("setup");
    let report = run_sequence(Arc::clone(&sequence), setup, config, &mut |_| {}).expect("run");
    (sequence, report)
}

/// Every frame's pose, bit for bit.
pub(crate) fn poses(report: &RunReport) -> Vec<[f64; 7]> {
    report
        .frames
        .iter()
        .filter_map(|f| f.camera_from_world)
        .map(|p| {
            let (t, q) = (p.translation.vector, p.rotation.quaternion().coords);
            [t.x, t.y, t.z, q.x, q.y, q.z, q.w]
        })
        .collect()
}

/// ATE (SE(3)), RPE per 100 m and coverage of a run against the sequence's ground truth.
pub(crate) fn score(sequence: &Sequence, report: &RunReport) -> Evaluation {
    score_aligned(sequence, report, AlignMode::Se3)
}

/// [`score`] after the alignment `align` (Sim(3) for a monocular run).
pub(crate) fn score_aligned(sequence: &Sequence, report: &RunReport, align: AlignMode) -> Evaluation {
    score_trajectory(sequence, &report.trajectory(), align)
}

/// ATE, RPE per 100 m and coverage of `estimate` (a run's, or one map's of it) against the
/// sequence's ground truth after the alignment `align`.
pub(crate) fn score_trajectory(sequence: &Sequence, estimate: &Trajectory, align: AlignMode) -> Evaluation {
    let times: Vec<f64> = sequence.frames().iter().map(|f| f.timestamp_s).collect();
    let truth = sequence.ground_truth().expect("ground truth").clone();
    let truth =
        if truth.timestamps_s().is_some() { truth } else { truth.with_timestamps(times.clone()).unwrap() };
    let options = EvalOptions {
        align,
        delta: Delta::Metres(100.0),
        frame_times_s: Some(times),
        ..EvalOptions::default()
    };
    evaluate(&truth, estimate, &options).expect("evaluate")
}

/// A copy of a KITTI-layout sequence in a temporary folder, to damage (images hard-linked where
/// the file system allows: a damaged image is replaced, never written through).
pub(crate) fn copy_sequence(source: &Path) -> tempfile::TempDir {
    let dir = tempfile::tempdir_in(env!("CARGO_TARGET_TMPDIR")).expect("temporary folder");
    for sub in ["image_0", "image_1"] {
        std::fs::create_dir_all(dir.path().join(sub)).expect("folder");
        for entry in std::fs::read_dir(source.join(sub)).expect("images") {
            let path = entry.expect("entry").path();
            let to = dir.path().join(sub).join(path.file_name().expect("name"));
            if std::fs::hard_link(&path, &to).is_err() {
                std::fs::copy(&path, &to).expect("copy");
            }
        }
    }
    for file in ["calib.txt", "times.txt", "poses.txt", "settings.yaml"] {
        std::fs::copy(source.join(file), dir.path().join(file)).expect("copy");
    }
    dir
}

/// Replaces image `sub/NNNNNN.png` of `dir` (a hard link to the clean copy: unlinked first).
pub(crate) fn replace_image(dir: &Path, sub: &str, index: usize, image: &dataset_io::GrayImage) {
    let path = dir.join(format!("{sub}/{index:06}.png"));
    std::fs::remove_file(&path).expect("unlink");
    image.save(&path).expect("write the damaged image");
}

/// The built-in route's first `frames` frames with both cameras black on `blind`, while the route
/// comes back into its first street (the camera goes on moving), run through the whole system:
/// tracking must be lost from the first black frame on every one of them, come back within five
/// frames of the images by one relocalization against the first pass's keyframes, stay tracked,
/// and keep the ATE within 0.1 % of the path. Returns the run for further checks.
pub(crate) fn blind_then_relocalized(
    blind: std::ops::Range<usize>,
    frames: usize,
    image: &dyn Fn(usize) -> dataset_io::GrayImage,
) -> RunReport {
    let source = synthetic(builtin_trajectory(800), Layout::KittiStereo);
    let dir = copy_sequence(&source);
    for i in blind.clone() {
        let blank = image(i);
        for sub in ["image_0", "image_1"] {
            replace_image(dir.path(), sub, i, &blank);
        }
    }
    let (sequence, report) = run(dir.path(), DatasetFormat::Kitti, Mode::Stereo, true, Some(frames));
    let lost: Vec<usize> =
        report.frames.iter().filter(|f| f.state == TrackingState::Lost).map(|f| f.index).collect();
    let back =
        report.frames[blind.end..].iter().position(|f| f.camera_from_world.is_some()).map(|p| p + blind.end);
    let e = score(&sequence, &report);
    let ate_percent = 100.0 * e.ape_translation.rmse / e.path_length_m;
    eprintln!(
        "blind {blind:?}: lost on {} frames ({:?} to {:?}), tracked again from {back:?} ({} relocalizations), ATE {:.3} m ({ate_percent:.3} % of {:.0} m) over {} tracked frames",
        lost.len(),
        lost.first(),
        lost.last(),
        report.relocalizations,
        e.ape_translation.rmse,
        e.path_length_m,
        report.tracked()
    );
    assert!(lost.first() == Some(&blind.start) && lost.len() >= blind.len(), "lost on {lost:?}");
    assert_eq!(report.relocalizations, 1);
    let back = back.expect("tracked again");
    assert!(back <= blind.end + 5, "relocalized at {back}");
    assert!(report.frames[back..].iter().all(|f| f.camera_from_world.is_some()), "lost again after {back}");
    assert!(ate_percent <= 0.1, "ATE {ate_percent} % of the path");
    report
}
