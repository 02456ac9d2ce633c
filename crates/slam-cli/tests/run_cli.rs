//! `slam run` as a user runs it, on a short synthetic sequence `slam synth` writes.

use std::process::Command;

fn slam(args: &[&str], env: &[(&str, &str)]) -> (bool, String, String) {
    let output = Command::new(env!("CARGO_BIN_EXE_slam"))
        .args(args)
        .envs(env.iter().copied())
        .output()
        .expect("run slam");
    (
        output.status.success(),
        String::from_utf8_lossy(&output.stdout).into_owned(),
        String::from_utf8_lossy(&output.stderr).into_owned(),
    )
}

/// A short synthetic KITTI sequence written by `slam synth` into a temporary folder: the folder
/// (kept alive by the caller) and the sequence's path.
fn synthetic(frames: usize) -> (tempfile::TempDir, String) {
    let dir = tempfile::tempdir().unwrap();
    let seq = dir.path().join("seq").to_str().unwrap().to_string();
    let (ok, _, stderr) = slam(&["synth", "--out", &seq, "--frames", &frames.to_string()], &[]);
    assert!(ok, "{stderr}");
    (dir, seq)
}

/// Asked for the GPU on a machine without one (no Vulkan driver is found), `slam run` says so,
/// extracts on the CPU and writes the same trajectory as `--backend cpu`.
#[test]
fn gpu_backend_without_a_gpu_falls_back_to_the_cpu() {
    let (dir, seq) = synthetic(8);
    let seq = seq.as_str();
    let no_driver =
        [("VK_DRIVER_FILES", "/nonexistent/icd.json"), ("VK_ICD_FILENAMES", "/nonexistent/icd.json")];
    let mut trajectories = Vec::new();
    for (backend, env) in [("cpu", &[][..]), ("gpu", &no_driver[..])] {
        let out = dir.path().join(backend);
        let (ok, stdout, stderr) =
            slam(&["run", "--dataset", seq, "--backend", backend, "--out", out.to_str().unwrap()], env);
        assert!(ok, "{stderr}");
        assert!(stdout.contains("tracked 8"), "{stdout}");
        let summary = std::fs::read_to_string(out.join("summary.json")).unwrap();
        assert!(summary.contains("\"backend\": \"cpu\""), "{summary}");
        if backend == "gpu" {
            assert!(
                stderr.contains("GPU extraction unavailable") && stderr.contains("on the CPU"),
                "{stderr}"
            );
        }
        trajectories.push(std::fs::read(out.join("trajectory_kitti.txt")).unwrap());
    }
    assert_eq!(trajectories[0], trajectories[1]);
    // `slam bench paper` says so in its tables rather than passing CPU figures off as the GPU's.
    let out = dir.path().join("paper");
    let args =
        ["bench", "paper", "--sequences", seq, "--runs", "1", "--versions", "cpu,gpu", "--tables", "1"];
    let (ok, _, stderr) = slam(&[&args[..], &["--out", out.to_str().unwrap()]].concat(), &no_driver);
    assert!(ok, "{stderr}");
    let table1 = std::fs::read_to_string(out.join("table1.md")).unwrap();
    let rows: Vec<&str> =
        table1.lines().filter(|l| l.starts_with("| cpu |") || l.starts_with("| gpu |")).collect();
    assert!(rows.len() == 2 && !rows[0].contains("(no GPU)") && rows[1].contains("(no GPU)"), "{table1}");
    assert!(table1.contains("(no GPU): no GPU extraction on this machine"), "{table1}");
}

/// `slam run` records the extraction graph's nodes, tracking and keyframe work of the first
/// `--trace-frames` frames into `trace.json` (Chrome trace events) and draws the last three in
/// `timeline.svg`.
#[test]
fn run_writes_the_dataflow_trace_and_timeline() {
    let (dir, seq) = synthetic(8);
    let seq = seq.as_str();
    let out = dir.path().join("run");
    let args = ["run", "--dataset", seq, "--trace-frames", "5", "--out", out.to_str().unwrap()];
    let (ok, stdout, stderr) = slam(&args, &[]);
    assert!(ok, "{stderr}");
    assert!(stdout.contains("trace.json, timeline.svg"), "{stdout}");
    let trace: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("trace.json")).unwrap()).unwrap();
    let events: Vec<&serde_json::Value> =
        trace["traceEvents"].as_array().unwrap().iter().filter(|e| e["ph"] == "X").collect();
    let count = |name: &str, frame: u64| {
        events.iter().filter(|e| e["name"] == name && e["args"]["frame"] == frame).count()
    };
    for frame in 0..5 {
        // Both images' graphs: 8 levels × 8 stages + merge each, once a frame; one tracking span.
        for side in ["left", "right"] {
            for level in 0..8 {
                for stage in
                    ["resize", "fast", "cells", "quadtree", "angle", "gaussian", "descriptor", "scale"]
                {
                    assert_eq!(
                        count(&format!("{side}/{stage}/{level}"), frame),
                        1,
                        "{side}/{stage}/{level} of {frame}"
                    );
                }
            }
            assert_eq!(count(&format!("{side}/merge"), frame), 1);
        }
        assert_eq!(count("track", frame), 1);
    }
    // Besides, the keyframes track: each keyframe's two halves on the lagged schedule.
    let mapping = ["keyframe", "mapping-begin", "mapping-complete"];
    let keyframe_spans = events.iter().filter(|e| mapping.iter().any(|m| e["name"] == *m)).count();
    assert_eq!(events.len(), 5 * (2 * 65 + 1) + keyframe_spans);
    let timeline = std::fs::read_to_string(out.join("timeline.svg")).unwrap();
    assert!(timeline.starts_with("<svg") && timeline.contains("frames 2–4"), "{timeline}");
}

/// `slam bench paper` on a short synthetic sequence: both tables and the results file, and the
/// two CPU versions give the same trajectory (pipelining changes the speed, not the result).
#[test]
fn bench_paper_writes_both_tables() {
    let (dir, seq) = synthetic(60);
    let seq = seq.as_str();
    let out = dir.path().join("paper");
    let args = ["bench", "paper", "--sequences", seq, "--runs", "1", "--versions", "cpu,cpu-pipe"];
    let (ok, stdout, stderr) = slam(&[&args[..], &["--out", out.to_str().unwrap()]].concat(), &[]);
    assert!(ok, "{stderr}");
    let table1 = std::fs::read_to_string(out.join("table1.md")).unwrap();
    let table2 = std::fs::read_to_string(out.join("table2.md")).unwrap();
    assert!(table1.contains("| cpu |") && table1.contains("| cpu-pipe |"), "{table1}");
    assert!(table2.contains("frames with a pose") && table2.contains("10 Hz"), "{table2}");
    let results = std::fs::read_to_string(out.join("results.json")).unwrap();
    assert!(results.contains("\"every_version_same_trajectory\": true"), "{results}");
    assert!(stdout.contains("Table I") && stdout.contains("Table II"), "{stdout}");
    // The plots: Table I's bars, one per version, and the trajectories over the ground truth.
    let bars = std::fs::read_to_string(out.join("fps.svg")).unwrap();
    assert!(bars.contains(">cpu-pipe<") && bars.matches("<rect x=").count() == 2 + 2, "{bars}");
    let drawn = std::fs::read_to_string(out.join("trajectories-seq-stereo.svg")).unwrap();
    assert_eq!(drawn.matches("<polyline").count(), 3, "ground truth and two versions");
    // Table I alone, local mapping on its own thread: no paced runs, no identity check.
    let alone = dir.path().join("alone");
    let thread = ["--tables", "1", "--mapping-thread", "--out", alone.to_str().unwrap()];
    let (ok, stdout, stderr) = slam(&[&args[..], &thread[..]].concat(), &[]);
    assert!(ok, "{stderr}");
    assert!(stdout.contains("mapping thread") && !stdout.contains("Table II"), "{stdout}");
    assert!(!alone.join("table2.md").exists());
    let results = std::fs::read_to_string(alone.join("results.json")).unwrap();
    assert!(results.contains("\"every_version_same_trajectory\": null"), "{results}");
    // Bad arguments are errors, not panics.
    let (ok, _, stderr) = slam(&[&args[..], &["--tables", "3"]].concat(), &[]);
    assert!(!ok && stderr.contains("the tables are 1 and 2"), "{stderr}");
    let (ok, _, stderr) = slam(&["bench", "paper", "--sequences", seq, "--versions", "fpga"], &[]);
    assert!(!ok && stderr.contains("unknown version fpga"), "{stderr}");
    let (ok, _, stderr) = slam(&["bench", "paper", "--sequences", seq, "--modes", "lidar"], &[]);
    assert!(!ok && stderr.contains("the modes are stereo and mono"), "{stderr}");
}

/// `slam run --mode mono` reads the left images alone, starts from two views and scores the run
/// after a Sim(3) alignment; without a vocabulary it refuses with the reason.
#[test]
fn run_in_monocular_mode() {
    let (dir, seq) = synthetic(40);
    let out = dir.path().join("mono");
    let (ok, stdout, stderr) =
        slam(&["run", "--dataset", &seq, "--mode", "mono", "--out", out.to_str().unwrap()], &[]);
    assert!(ok, "{stderr}");
    assert!(stdout.contains("Sim(3)-aligned"), "{stdout}");
    let summary = std::fs::read_to_string(out.join("summary.json")).unwrap();
    assert!(
        summary.contains("\"mode\": \"monocular\"") && summary.contains("\"alignment\": \"Sim(3)\""),
        "{summary}"
    );
    let tracked =
        stdout.split("tracked ").nth(1).and_then(|t| t.split_whitespace().next()?.parse::<usize>().ok());
    // This 40-frame route starts from frames 0–1, is lost at frame 2 within its first five
    // keyframes, throws that map away (ORB-SLAM2's reset) and starts again from frames 7–8.
    assert!(tracked.is_some_and(|n| n >= 30), "{stdout}");
    let (ok, _, stderr) = slam(&["run", "--dataset", &seq, "--mode", "mono", "--vocabulary", "none"], &[]);
    assert!(!ok && stderr.contains("monocular mode needs a vocabulary"), "{stderr}");
}

/// `--rerun FILE.rrd`: with the `rerun` feature, a Rerun recording of the run (its magic bytes,
/// the entities it logs); without it, an error that says how to build it, before any work.
#[test]
fn rerun_recording_or_the_reason_there_is_none() {
    let (dir, seq) = synthetic(20);
    let rrd = dir.path().join("run.rrd");
    let out = dir.path().join("out");
    let args = ["run", "--dataset", &seq, "--rerun", rrd.to_str().unwrap(), "--out", out.to_str().unwrap()];
    let (ok, _, stderr) = slam(&args, &[]);
    if cfg!(feature = "rerun") {
        assert!(ok, "{stderr}");
        let bytes = std::fs::read(&rrd).unwrap();
        assert!(bytes.starts_with(b"RRF2"), "not a Rerun file");
        let text = String::from_utf8_lossy(&bytes);
        for entity in ["world/camera", "world/map/points", "world/ground_truth", "world/final_trajectory"] {
            assert!(text.contains(entity), "{entity} not logged");
        }
    } else {
        assert!(!ok && stderr.contains("-F rerun"), "{stderr}");
        assert!(!rrd.exists() && !out.exists(), "nothing done");
    }
}

/// Ten black frames (90–99) on the first pass of a 130-frame sequence: `slam run` starts a new
/// map at frame 100, says so, and writes that map's frames to their own trajectory files and
/// `summary.json` (the route does not come back, so the maps stay apart); with
/// `--orbslam2-recovery` the run stays lost from frame 90 on and has one map.
#[test]
fn a_new_map_after_a_blackout_gets_its_own_trajectory_files() {
    let (dir, seq) = synthetic(130);
    let black = image::GrayImage::new(1241, 376);
    for i in 90..100 {
        for sub in ["image_0", "image_1"] {
            black.save(format!("{seq}/{sub}/{i:06}.png")).unwrap();
        }
    }
    let lines = |path: &std::path::Path| std::fs::read_to_string(path).unwrap().lines().count();
    let out = dir.path().join("atlas");
    let (ok, stdout, stderr) = slam(&["run", "--dataset", &seq, "--out", out.to_str().unwrap()], &[]);
    assert!(ok, "{stderr}");
    assert!(stdout.contains("maps   2: 0 from frame 0; 1 from frame 100\n"), "{stdout}");
    assert_eq!(lines(&out.join("trajectory_tum.txt")), 90, "the first map's frames");
    assert_eq!(lines(&out.join("trajectory_map1_tum.txt")), 30, "the new map's frames");
    assert_eq!(lines(&out.join("trajectory_map1_kitti.txt")), 130, "a KITTI line per frame");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let maps = summary["maps"].as_array().expect("maps");
    assert_eq!(maps.len(), 2);
    assert_eq!((maps[1]["first_frame"].as_u64(), maps[1]["frames"].as_u64()), (Some(100), Some(30)));
    assert!(maps[1]["merged_into"].is_null());

    let out = dir.path().join("orbslam2");
    let (ok, stdout, stderr) =
        slam(&["run", "--dataset", &seq, "--orbslam2-recovery", "--out", out.to_str().unwrap()], &[]);
    assert!(ok, "{stderr}");
    assert!(stdout.contains("lost 40") && !stdout.contains("maps "), "{stdout}");
    assert!(!out.join("trajectory_map1_tum.txt").exists());
}

/// `--replay-kept` reads the frames a paced run kept from its frames.csv and gives its
/// trajectory byte for byte; a file that is not a frames.csv is refused with its name.
#[test]
fn a_paced_run_replays_from_its_frames_csv() {
    let (dir, seq) = synthetic(60);
    let paced = dir.path().join("paced");
    let common = ["run", "--dataset", seq.as_str(), "--vocabulary", "none"];
    let (ok, _, stderr) = slam(
        &[&common[..], &["--realtime", "--rate", "200", "--out", paced.to_str().unwrap()]].concat(),
        &[],
    );
    assert!(ok, "{stderr}");
    let csv = paced.join("frames.csv");
    let replay = dir.path().join("replay");
    let args = ["--replay-kept", csv.to_str().unwrap(), "--out", replay.to_str().unwrap()];
    let (ok, _, stderr) = slam(&[&common[..], &args[..]].concat(), &[]);
    assert!(ok, "{stderr}");
    let bytes = |d: &std::path::Path| std::fs::read(d.join("trajectory_kitti.txt")).unwrap();
    assert_eq!(bytes(&paced), bytes(&replay), "the replay gives the paced run's trajectory");
    let summary = std::fs::read_to_string(replay.join("summary.json")).unwrap();
    assert!(summary.contains("\"replayed_kept_frames\": "), "{summary}");
    let not_csv = dir.path().join("not.csv");
    std::fs::write(&not_csv, "frame;state\n").unwrap();
    let (ok, _, stderr) = slam(&[&common[..], &["--replay-kept", not_csv.to_str().unwrap()]].concat(), &[]);
    assert!(!ok && stderr.contains("not.csv") && stderr.contains("`state`"), "{stderr}");
}
