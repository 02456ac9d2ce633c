//! Architecture invariants of ARCHITECTURE.md, checked on the manifests rather than only written.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("workspace root").to_path_buf()
}

/// Every crate's manifest text, by crate folder name.
fn manifests() -> BTreeMap<String, String> {
    let crates = workspace_root().join("crates");
    let mut out = BTreeMap::new();
    for entry in std::fs::read_dir(&crates).expect("crates/") {
        let dir = entry.expect("entry").path();
        let manifest = dir.join("Cargo.toml");
        if manifest.is_file() {
            let name = dir.file_name().unwrap().to_string_lossy().into_owned();
            out.insert(name, std::fs::read_to_string(manifest).expect("readable manifest"));
        }
    }
    out
}

/// Names of the dependencies under `[dependencies]` (not dev or build).
fn dependencies(manifest: &str) -> Vec<String> {
    let mut in_section = false;
    let mut names = Vec::new();
    for line in manifest.lines() {
        let line = line.trim();
        if line.starts_with('[') {
            in_section = line == "[dependencies]";
        } else if in_section && !line.is_empty() && !line.starts_with('#') {
            let name = line.split(['=', '.']).next().unwrap_or("").trim();
            names.push(name.to_string());
        }
    }
    names
}

/// Which of our crates each crate may depend on (DESIGN.md's crate table).
const ALLOWED: &[(&str, &[&str])] = &[
    ("vx-graph", &[]),
    ("orb-features", &["vx-graph"]),
    ("gpu-kernels", &["vx-graph", "orb-features"]),
    ("geometry", &[]),
    ("map", &["geometry"]),
    ("bundle-adjust", &["geometry"]),
    ("tracking", &["geometry", "map", "bundle-adjust", "orb-features"]),
    ("mapping", &["geometry", "map", "bundle-adjust"]),
    // orb-features for its descriptor matching helpers only (ARCHITECTURE.md says why).
    ("loop-closing", &["geometry", "map", "bundle-adjust", "orb-features"]),
    ("dataset-io", &["geometry"]),
    ("synth", &["geometry", "dataset-io"]),
    ("metrics", &["geometry"]),
    ("slam", &["*"]),
    ("slam-cli", &["slam"]),
    ("test-data", &[]),
];

#[test]
fn crates_depend_only_on_what_the_design_allows() {
    let manifests = manifests();
    let ours: Vec<&String> = manifests.keys().collect();
    for (name, manifest) in &manifests {
        let allowed = ALLOWED
            .iter()
            .find(|(n, _)| n == name)
            .unwrap_or_else(|| {
                panic!("crate {name} is not in the tidy table: add it with its allowed dependencies")
            })
            .1;
        for dep in dependencies(manifest) {
            if ours.contains(&&dep) && !allowed.contains(&"*") {
                assert!(allowed.contains(&dep.as_str()), "{name} must not depend on {dep}");
            }
        }
    }
}

#[test]
fn gpu_and_application_dependencies_stay_in_their_crate() {
    for (name, manifest) in manifests() {
        for dep in dependencies(&manifest) {
            match dep.as_str() {
                "wgpu" | "naga" => assert_eq!(name, "gpu-kernels", "only gpu-kernels touches wgpu"),
                "clap" | "anyhow" | "indicatif" => {
                    assert_eq!(name, "slam-cli", "{dep} belongs to the binary only")
                }
                _ => {}
            }
        }
    }
}

#[test]
fn every_crate_uses_the_workspace_lints() {
    let mut all = manifests();
    all.insert("tests".into(), std::fs::read_to_string(workspace_root().join("tests/Cargo.toml")).unwrap());
    for (name, manifest) in all {
        assert!(manifest.contains("[lints]\nworkspace = true"), "{name} must set [lints] workspace = true");
    }
}

/// Every `.rs` file under `dir`, recursively.
fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).expect("readable folder") {
        let path = entry.expect("entry").path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// `unsafe_code` is denied workspace-wide; the one audited exception is the call of a kernel's
/// AVX2 copy in `orb_features::simd::multiversion!`, made only after the processor was seen to
/// have AVX2. A new `unsafe` anywhere else fails here and needs a reason.
#[test]
fn unsafe_code_stays_in_its_one_audited_place() {
    let mut files = Vec::new();
    rust_files(&workspace_root().join("crates"), &mut files);
    let mut found = Vec::new();
    for file in &files {
        let text = std::fs::read_to_string(file).expect("readable source");
        for (i, line) in text.lines().enumerate() {
            let code = line.split("//").next().unwrap_or("");
            if code.contains("unsafe {") || code.contains("unsafe fn") || code.contains("unsafe impl") {
                let relative = file.strip_prefix(workspace_root()).unwrap_or(file).display().to_string();
                found.push(format!("{relative}:{}", i + 1));
            }
        }
    }
    assert_eq!(found.len(), 1, "unsafe code outside its audited place: {found:?}");
    assert!(found[0].starts_with("crates/orb-features/src/simd.rs:"), "{found:?}");
}
