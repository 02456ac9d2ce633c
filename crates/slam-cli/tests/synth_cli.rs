//! `slam synth`'s tiers and features, and `slam bench robust` on a short replay, as a user runs
//! them.

mod common;

use common::slam;

#[test]
fn the_hard_tier_writes_masks_beside_the_images_and_names_its_features() {
    let dir = tempfile::tempdir().unwrap();
    let hard = dir.path().join("hard");
    let (ok, stdout, stderr) =
        slam(&["synth", "--tier", "hard", "--frames", "3", "--out", hard.to_str().unwrap()]);
    assert!(ok, "{stderr}");
    assert!(stdout.contains("moving objects"), "{stdout}");
    for name in ["image_0/000002.png", "image_1/000002.png", "mask_0/000002.png", "mask_1/000000.png"] {
        assert!(hard.join(name).is_file(), "{name} missing");
    }
    // Without traffic there is nothing to mask.
    let still = dir.path().join("still");
    let args = [
        "synth",
        "--tier",
        "hard",
        "--without",
        "traffic",
        "--frames",
        "2",
        "--out",
        still.to_str().unwrap(),
    ];
    let (ok, _, stderr) = slam(&args);
    assert!(ok, "{stderr}");
    assert!(still.join("image_0/000001.png").is_file() && !still.join("mask_0").exists());
    // A feature that does not exist is named, with the ones that do.
    let (ok, _, stderr) = slam(&["synth", "--with", "snow", "--out", dir.path().join("x").to_str().unwrap()]);
    assert!(!ok && stderr.contains("snow") && stderr.contains("traffic, sun"), "{stderr}");
    // An empty folder of photo textures is an error naming it.
    let (empty, photo) = (dir.path().join("empty"), dir.path().join("p"));
    std::fs::create_dir(&empty).unwrap();
    let args =
        ["synth", "--textures", empty.to_str().unwrap(), "--frames", "1", "--out", photo.to_str().unwrap()];
    let (ok, _, stderr) = slam(&args);
    assert!(!ok && stderr.contains("no PNG images") && stderr.contains("empty"), "{stderr}");
}

#[test]
fn bench_robust_tabulates_both_tiers_of_a_replay() {
    let dir = tempfile::tempdir().unwrap();
    // A replay of the built-in route's first 40 poses, as a KITTI poses file named 04.
    let route = dir.path().join("route");
    let (ok, _, stderr) = slam(&["synth", "--frames", "40", "--out", route.to_str().unwrap()]);
    assert!(ok, "{stderr}");
    let poses = dir.path().join("poses");
    std::fs::create_dir(&poses).unwrap();
    std::fs::copy(route.join("poses.txt"), poses.join("04.txt")).unwrap();
    let (out, cache) = (dir.path().join("robust"), dir.path().join("cache"));
    let args = [
        "bench",
        "robust",
        "--poses-dir",
        poses.to_str().unwrap(),
        "--sequences",
        "04",
        "--vocabulary",
        "none",
        "--cache",
        cache.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    let (ok, stdout, stderr) = slam(&args);
    assert!(ok, "{stderr}");
    assert!(
        stdout.contains("| KITTI 04 replay | clean |") && stdout.contains("| KITTI 04 replay | hard |"),
        "{stdout}"
    );
    let results: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("results.json")).unwrap()).unwrap();
    let runs = results["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 2);
    for run in runs {
        assert_eq!(run["frames"], 40);
        // Both tiers of this short stretch are tracked throughout, and nothing was false.
        assert!(run["coverage_percent"].as_f64().unwrap() > 99.0, "{run}");
        assert!(run["ate_m"].as_f64().unwrap() < 0.5, "{run}");
        assert_eq!(run["false_relocalizations"], 0);
        assert_eq!(run["false_loops"], 0);
    }
    assert!(out.join("robust.md").is_file() && out.join("trajectories-kitti-04-replay.svg").is_file());
}
