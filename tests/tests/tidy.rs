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

/// A row of ARCHITECTURE.md's crate table.
struct Layered {
    layer: u32,
    may_depend_on: Vec<String>,
}

/// ARCHITECTURE.md's crate table (`| `crate` | layer | owns | may depend on |`), by crate name.
fn crate_table() -> BTreeMap<String, Layered> {
    let text = std::fs::read_to_string(workspace_root().join("ARCHITECTURE.md")).expect("ARCHITECTURE.md");
    let section = text.split("## Crates and layers").nth(1).expect("ARCHITECTURE.md has a crate table");
    let names =
        |cell: &str| -> Vec<String> { cell.split('`').skip(1).step_by(2).map(str::to_string).collect() };
    let mut table = BTreeMap::new();
    for row in section.lines().take_while(|l| !l.starts_with("## ")).filter(|l| l.starts_with("| `")) {
        let cells: Vec<&str> = row.trim_matches('|').split('|').map(str::trim).collect();
        assert_eq!(cells.len(), 4, "crate table row {row:?}: four cells");
        let name = names(cells[0]).pop().unwrap_or_else(|| panic!("crate table row {row:?}: no crate"));
        let layer =
            cells[1].parse().unwrap_or_else(|_| panic!("crate table row {row:?}: layer {:?}", cells[1]));
        let row = Layered { layer, may_depend_on: names(cells[3]) };
        assert!(table.insert(name.clone(), row).is_none(), "crate {name} twice in the crate table");
    }
    table
}

#[test]
fn crates_depend_on_lower_layers_exactly_as_the_crate_table_says() {
    let manifests = manifests();
    let table = crate_table();
    for name in table.keys() {
        assert!(manifests.contains_key(name), "the crate table lists {name}, which is not in crates/");
    }
    for (name, manifest) in &manifests {
        let row = table.get(name).unwrap_or_else(|| {
            panic!(
                "crate {name} is not in ARCHITECTURE.md's crate table: add it with its layer and dependencies"
            )
        });
        let mut ours: Vec<String> =
            dependencies(manifest).into_iter().filter(|d| manifests.contains_key(d)).collect();
        let mut listed = row.may_depend_on.clone();
        ours.sort();
        listed.sort();
        assert_eq!(ours, listed, "{name}: its manifest's workspace dependencies and the crate table differ");
        for dep in &row.may_depend_on {
            let below = table.get(dep).map(|d| d.layer);
            assert!(
                below.is_some_and(|l| l < row.layer),
                "{name} (layer {}) depends on {dep} (layer {below:?}): dependencies run down the layers",
                row.layer
            );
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
fn the_facade_without_default_features_builds_no_gpu_and_no_renderer() {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = std::process::Command::new(cargo)
        .args([
            "tree",
            "--offline",
            "-p",
            "slam",
            "--no-default-features",
            "-e",
            "normal",
            "--prefix",
            "none",
        ])
        .current_dir(workspace_root())
        .output()
        .expect("cargo tree runs");
    assert!(out.status.success(), "cargo tree failed: {}", String::from_utf8_lossy(&out.stderr));
    let tree = String::from_utf8_lossy(&out.stdout);
    let crates: Vec<&str> = tree.lines().filter_map(|l| l.split_whitespace().next()).collect();
    assert!(crates.contains(&"tracking"), "cargo tree lists the facade's crates:\n{tree}");
    for heavy in ["wgpu", "naga", "gpu-kernels", "synth"] {
        assert!(!crates.contains(&heavy), "slam --no-default-features pulls in {heavy}:\n{tree}");
    }
}

/// The value of `key = ...` in a manifest's `[package]` section, if set there.
fn package_field<'a>(manifest: &'a str, key: &str) -> Option<&'a str> {
    let package = manifest.split("[package]").nth(1)?.split("\n[").next()?;
    package.lines().find_map(|l| {
        let (k, v) = l.split_once('=')?;
        (k.trim() == key).then(|| v.trim())
    })
}

#[test]
fn every_crate_has_package_metadata_and_a_readme() {
    for (name, manifest) in manifests() {
        for key in ["description", "license.workspace", "repository.workspace", "keywords", "categories"] {
            assert!(package_field(&manifest, key).is_some(), "{name}: [package] lacks {key}");
        }
        assert_eq!(
            package_field(&manifest, "readme"),
            Some("\"README.md\""),
            "{name}: readme = \"README.md\""
        );
        let readme = workspace_root().join("crates").join(&name).join("README.md");
        let text =
            std::fs::read_to_string(&readme).unwrap_or_else(|_| panic!("{} is missing", readme.display()));
        assert!(text.starts_with(&format!("# {name}\n")), "{}: starts with `# {name}`", readme.display());
        if text.contains("```rust") {
            let lib = workspace_root().join("crates").join(&name).join("src/lib.rs");
            let lib = std::fs::read_to_string(&lib).unwrap_or_default();
            assert!(
                lib.contains("#[doc = include_str!(\"../README.md\")]"),
                "{name}: its README's Rust example must run as a doctest (include it in src/lib.rs)"
            );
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
