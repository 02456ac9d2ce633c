//! `slam vocab` as a user runs it: train on a folder of images, convert to ORB-SLAM2's text
//! format and back, and run SLAM with the result.

mod common;

use common::slam;

#[test]
fn train_convert_and_run() {
    let dir = tempfile::tempdir().unwrap();
    let path = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    let (ok, _, stderr) = slam(&["synth", "--out", &path("seq"), "--frames", "8"]);
    assert!(ok, "{stderr}");
    let (ok, _, stderr) = slam(&[
        "vocab",
        "train",
        "--images",
        &path("seq/image_0"),
        "--levels",
        "3",
        "--out",
        &path("v.dfvoc"),
    ]);
    assert!(ok, "{stderr}");
    assert!(stderr.contains("trained on 8 images") && stderr.contains("k 10, L 3"), "{stderr}");
    let (ok, _, stderr) = slam(&["vocab", "convert", "--input", &path("v.dfvoc"), "--out", &path("v.txt")]);
    assert!(ok, "{stderr}");
    let text = std::fs::read_to_string(path("v.txt")).unwrap();
    assert!(text.starts_with("10 3 0 0\n"), "{}", &text[..40.min(text.len())]);
    let (ok, _, stderr) =
        slam(&["vocab", "convert", "--input", &path("v.txt"), "--out", &path("back.dfvoc")]);
    assert!(ok, "{stderr}");
    assert_eq!(std::fs::read(path("v.dfvoc")).unwrap(), std::fs::read(path("back.dfvoc")).unwrap());

    let (ok, stdout, stderr) =
        slam(&["run", "--dataset", &path("seq"), "--vocabulary", &path("v.txt"), "--out", &path("run")]);
    assert!(ok, "{stderr}");
    assert!(stdout.contains("tracked 8"), "{stdout}");
    let summary = std::fs::read_to_string(path("run/summary.json")).unwrap();
    assert!(summary.contains(&format!("\"vocabulary\": \"{}\"", path("v.txt"))), "{summary}");

    // A damaged file is an error naming the file and the line, not a panic.
    let broken = text.replacen("10 3 0 0\n", "10 3 0 0\n0 1 7 7\n", 1);
    std::fs::write(path("broken.txt"), broken).unwrap();
    let (ok, _, stderr) =
        slam(&["vocab", "convert", "--input", &path("broken.txt"), "--out", &path("x.dfvoc")]);
    assert!(!ok);
    assert!(stderr.contains("broken.txt:2: node 1: descriptor byte 2"), "{stderr}");
    assert!(!dir.path().join("x.dfvoc").exists(), "nothing written");
    let (ok, _, stderr) = slam(&["vocab", "train", "--images", &path("seq"), "--out", &path("y.dfvoc")]);
    assert!(!ok && stderr.contains("no PNG or JPEG images"), "{stderr}");
}
