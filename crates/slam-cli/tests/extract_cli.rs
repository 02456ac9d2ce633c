//! `slam extract` as a user runs it.
#![allow(clippy::print_stderr)] // skips say why

mod common;

use common::slam;

#[test]
fn writes_orbslam2_format_files() {
    let (Some(image), Some(reference)) = (
        test_data::shared_data("kitti/00/image_0/000000.png"),
        test_data::shared_data("reference/orbslam2-extractor/kitti00_image_0_000000.txt"),
    ) else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let (ok, stdout, stderr) =
        slam(&["extract", image.to_str().unwrap(), "--out", dir.path().to_str().unwrap()]);
    assert!(ok, "{stderr}");
    assert!(stdout.contains("median") && stdout.contains("ms per image"), "{stdout}");
    let ours = std::fs::read_to_string(dir.path().join("000000.txt")).unwrap();
    let theirs = std::fs::read_to_string(reference).unwrap();
    // The first keypoint, in ORB-SLAM2's own order, is the same point with the same descriptor.
    let field = |line: &str, i: usize| line.split_whitespace().nth(i).unwrap_or("").to_string();
    let (a, b) = (ours.lines().next().unwrap(), theirs.lines().next().unwrap());
    for i in [0, 1, 2, 4, 5] {
        assert_eq!(field(a, i), field(b, i), "field {i}: {a} vs {b}");
    }
    assert!((ours.lines().count() as i64 - theirs.lines().count() as i64).abs() < 20);

    // Fewer features and another FAST threshold are honoured.
    let (ok, _, stderr) = slam(&[
        "extract",
        image.to_str().unwrap(),
        "--features",
        "500",
        "--fast",
        "30,10",
        "--out",
        dir.path().to_str().unwrap(),
    ]);
    assert!(ok, "{stderr}");
    let fewer = std::fs::read_to_string(dir.path().join("000000.txt")).unwrap().lines().count();
    assert!((490..=520).contains(&fewer), "{fewer}");
}

#[test]
fn bad_input_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let not_png = dir.path().join("text.png");
    std::fs::write(&not_png, "hello").unwrap();
    let tiny = dir.path().join("tiny.png");
    image::GrayImage::new(40, 40).save(&tiny).unwrap();
    let deep = dir.path().join("deep.png");
    image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::new(100, 100).save(&deep).unwrap();
    let cases = [
        (not_png.to_str().unwrap().to_string(), "text.png: cannot decode"),
        (tiny.to_str().unwrap().to_string(), "at least 62×62"),
        (deep.to_str().unwrap().to_string(), "expected an 8-bit"),
        (dir.path().join("missing.png").to_str().unwrap().to_string(), "missing.png"),
    ];
    for (path, needle) in cases {
        let (ok, _, stderr) = slam(&["extract", &path, "--out", dir.path().to_str().unwrap()]);
        assert!(!ok && stderr.contains(needle) && !stderr.contains("panicked"), "{path}: {stderr}");
    }
    let (ok, _, stderr) = slam(&["extract", "x.png", "--levels", "0"]);
    assert!(!ok && stderr.contains("n_levels"), "{stderr}");
}

#[test]
fn graph_mode_writes_the_same_files_and_a_trace() {
    let Some(kitti) = test_data::shared_data("kitti/00") else { return };
    let images: Vec<String> =
        (0..3).map(|i| kitti.join(format!("image_0/{i:06}.png")).to_str().unwrap().to_string()).collect();
    let (plain, graph) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let trace = graph.path().join("trace.json");
    let mut args: Vec<&str> = vec!["extract"];
    args.extend(images.iter().map(String::as_str));
    let (ok, _, stderr) = slam(&[args.as_slice(), &["--out", plain.path().to_str().unwrap()]].concat());
    assert!(ok, "{stderr}");
    let graph_args = [
        "--graph",
        "--pipeline",
        "2",
        "--threads",
        "2",
        "--trace",
        trace.to_str().unwrap(),
        "--out",
        graph.path().to_str().unwrap(),
    ];
    let (ok, stdout, stderr) = slam(&[args.as_slice(), &graph_args].concat());
    assert!(ok, "{stderr}");
    assert!(stdout.contains("65 nodes"), "{stdout}");
    for i in 0..3 {
        let name = format!("{i:06}.txt");
        assert_eq!(
            std::fs::read(plain.path().join(&name)).unwrap(),
            std::fs::read(graph.path().join(&name)).unwrap(),
            "{name}"
        );
    }
    let trace = std::fs::read_to_string(trace).unwrap();
    assert_eq!(trace.matches("\"ph\":\"X\"").count(), 3 * 65);
}

/// `--backend gpu`, plain and as a pipelined graph, writes the same files as the CPU, byte for
/// byte (any Vulkan adapter; lavapipe in CI), and the graph's trace shows the GPU nodes. Skips
/// where there is no adapter (fails in CI).
#[test]
fn gpu_backend_writes_the_same_files() {
    let Some(kitti) = test_data::shared_data("kitti/00") else { return };
    if let Err(e) = slam::gpu_kernels::GpuContext::new() {
        test_data::skip(&format!("no GPU: {e}"));
        return;
    }
    let images: Vec<String> =
        (0..2).map(|i| kitti.join(format!("image_0/{i:06}.png")).to_str().unwrap().to_string()).collect();
    let dirs: Vec<tempfile::TempDir> = (0..3).map(|_| tempfile::tempdir().unwrap()).collect();
    let trace = dirs[2].path().join("trace.json");
    let variants: [&[&str]; 3] = [
        &["--backend", "cpu"],
        &["--backend", "gpu"],
        &["--backend", "gpu", "--graph", "--pipeline", "2", "--trace", trace.to_str().unwrap()],
    ];
    for (variant, dir) in variants.iter().zip(&dirs) {
        let mut args: Vec<&str> = vec!["extract"];
        args.extend(images.iter().map(String::as_str));
        args.extend_from_slice(variant);
        args.extend_from_slice(&["--out", dir.path().to_str().unwrap()]);
        let (ok, stdout, stderr) = slam(&args);
        assert!(ok, "{variant:?}: {stderr}");
        assert!(stdout.contains("images"), "{stdout}");
    }
    for i in 0..2 {
        let name = format!("{i:06}.txt");
        let cpu = std::fs::read(dirs[0].path().join(&name)).unwrap();
        for dir in &dirs[1..] {
            assert_eq!(cpu, std::fs::read(dir.path().join(&name)).unwrap(), "{name}");
        }
    }
    let trace = std::fs::read_to_string(trace).unwrap();
    assert_eq!(trace.matches("gpu/describe").count(), 2, "one describe node per image");
}
