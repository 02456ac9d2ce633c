//! `slam eval` as a user runs it: output, JSON, plot, and errors on bad input.

use std::path::Path;
use std::process::{Command, Output};

fn slam(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_slam")).args(args).output().expect("run slam")
}

fn text(output: &Output) -> (String, String) {
    (
        String::from_utf8_lossy(&output.stdout).into_owned(),
        String::from_utf8_lossy(&output.stderr).into_owned(),
    )
}

#[test]
fn scores_kitti00_like_evo_and_writes_json_and_plot() {
    let Some(data) = test_data::shared_data("") else { return };
    let dir = tempfile::tempdir().unwrap();
    let (json, svg) = (dir.path().join("e.json"), dir.path().join("e.svg"));
    let gt = data.join("kitti/00/poses.txt");
    let est = data.join("trajectories/KITTI_00_ORB.txt");
    let output = slam(&[
        "eval",
        "--gt",
        gt.to_str().unwrap(),
        "--est",
        est.to_str().unwrap(),
        "--delta",
        "100",
        "--delta-unit",
        "m",
        "--json",
        json.to_str().unwrap(),
        "--plot",
        svg.to_str().unwrap(),
    ]);
    let (stdout, stderr) = text(&output);
    assert!(output.status.success(), "{stderr}");
    assert!(stdout.contains("APE trans (m)      1.303450"), "{stdout}");
    assert!(stdout.contains("36 pairs"), "{stdout}");

    let report: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    for key in ["ape", "rpe"] {
        for stat in ["rmse", "mean", "median", "std", "min", "max"] {
            assert!(report[key][stat].is_f64(), "{key}.{stat} in {report}");
        }
    }
    assert!((report["ape"]["rmse"].as_f64().unwrap() - 1.303450).abs() < 1e-6);
    assert!((report["rpe"]["rmse"].as_f64().unwrap() - 1.193976).abs() < 1e-5);
    assert!((report["kitti"]["t_rel"].as_f64().unwrap() - 0.70).abs() < 0.005);
    assert!(report["kitti"]["r_rel"].is_f64());
    assert_eq!(report["coverage"].as_f64(), Some(100.0));
    let plot = std::fs::read_to_string(&svg).unwrap();
    assert!(plot.starts_with("<svg") && plot.matches("<polyline").count() == 2);
}

fn write(dir: &Path, name: &str, content: &str) -> String {
    let path = dir.join(name);
    std::fs::write(&path, content).unwrap();
    path.to_str().unwrap().to_string()
}

#[test]
fn malformed_input_is_an_error_naming_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let good = write(dir.path(), "good.txt", &"1 0 0 0 0 1 0 0 0 0 1 0\n".repeat(3));
    let cases = [
        ("missing.txt", None, "missing.txt"),
        ("empty.txt", Some(""), "empty.txt: no poses"),
        ("short.txt", Some("1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 0 0 1 0 0 0 0 1\n"), "short.txt:2:"),
        ("nan.txt", Some("1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 NaN 0 1 0 0 0 0 1 0\n"), "nan.txt:2: column 4"),
        (
            "columns.txt",
            Some("1 0 0 0 0 1 0 0 0 0 1 0\n1 2 3 4 5\n"),
            "columns.txt:2: expected 12 values, found 5",
        ),
        ("length.txt", Some(&"1 0 0 0 0 1 0 0 0 0 1 0\n".repeat(2)), "3 poses and the estimate 2"),
    ];
    for (name, content, needle) in cases {
        let est = match content {
            Some(content) => write(dir.path(), name, content),
            None => dir.path().join(name).to_str().unwrap().to_string(),
        };
        let output = slam(&["eval", "--gt", &good, "--est", &est, "--format", "kitti"]);
        let (_, stderr) = text(&output);
        assert!(!output.status.success(), "{name} was accepted");
        assert!(stderr.contains(needle), "{name}: {stderr}");
        assert!(!stderr.contains("panicked"), "{name}: {stderr}");
    }
}
