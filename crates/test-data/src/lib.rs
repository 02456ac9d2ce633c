//! Locating the shared reference data (`../shared/data` beside the workspace) from tests.
//!
//! Tests that need real data call [`require`], which fails the test with a message saying where the
//! data should be when it is absent (CI has it: a test that passes without its data proves
//! nothing), or [`shared_data`], which returns early with the printed reason outside CI. Tests that
//! need something else a developer's machine may lack (a Vulkan adapter) call [`skip`]. In CI
//! ([`in_ci`]) both fail instead of skipping.
#![allow(clippy::print_stderr)]

use std::path::PathBuf;

/// The root of the shared data: `$SLAM_SHARED_DATA` when set, else `<workspace>/../shared/data`.
fn root() -> PathBuf {
    std::env::var_os("SLAM_SHARED_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data"))
}

/// Whether the tests run in CI: the `CI` variable set (as CI services and `.ci/run` set it) to
/// anything but empty, `0` or `false`. CI has the shared data and a Vulkan adapter (lavapipe).
pub fn in_ci() -> bool {
    std::env::var("CI").is_ok_and(|v| !matches!(v.trim(), "" | "0" | "false"))
}

/// Prints why the calling test skips (the caller then returns); in CI ([`in_ci`]) fails the
/// test with that reason instead, since there nothing may be missing.
pub fn skip(reason: &str) {
    assert!(!in_ci(), "{reason}: CI has it, so the test fails rather than skip");
    eprintln!("skipping: {reason}");
}

/// The folder of shared data if it holds `relative`, else `None` after printing why the test skips
/// (in CI, the test fails: [`skip`]).
pub fn shared_data(relative: &str) -> Option<PathBuf> {
    let path = root().join(relative);
    if path.exists() {
        Some(path)
    } else {
        skip(&format!("{} is absent (set SLAM_SHARED_DATA to the shared data folder)", path.display()));
        None
    }
}

/// The path of `relative` in the shared data; panics, naming the path and how to set it, when it
/// is absent.
pub fn require(relative: &str) -> PathBuf {
    let path = root().join(relative);
    assert!(
        path.exists(),
        "{} is absent: this test needs the shared data (set SLAM_SHARED_DATA to its folder)",
        path.display()
    );
    path
}
