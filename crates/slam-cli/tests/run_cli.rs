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

/// Asked for the GPU on a machine without one (no Vulkan driver is found), `slam run` says so,
/// extracts on the CPU and writes the same trajectory as `--backend cpu`.
#[test]
fn gpu_backend_without_a_gpu_falls_back_to_the_cpu() {
    let dir = tempfile::tempdir().unwrap();
    let seq = dir.path().join("seq");
    let seq = seq.to_str().unwrap();
    let (ok, _, stderr) = slam(&["synth", "--out", seq, "--frames", "8"], &[]);
    assert!(ok, "{stderr}");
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
}
