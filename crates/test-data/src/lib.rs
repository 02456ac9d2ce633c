//! Locating the shared reference data (`../shared/data` beside the workspace) from tests.
//!
//! Tests that need real data call [`shared_data`] and return early, with the printed reason, when
//! it is absent, so that a fresh checkout without the data still passes.
#![allow(clippy::print_stderr)]

use std::path::PathBuf;

/// The folder of shared data if it holds `relative`, else `None` after printing why the test skips.
///
/// The root is `$SLAM_SHARED_DATA` when set, else `<workspace>/../shared/data`.
pub fn shared_data(relative: &str) -> Option<PathBuf> {
    let root = std::env::var_os("SLAM_SHARED_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data"));
    let path = root.join(relative);
    if path.exists() {
        Some(path)
    } else {
        eprintln!("skipping: {} is absent (set SLAM_SHARED_DATA to the shared data folder)", path.display());
        None
    }
}
