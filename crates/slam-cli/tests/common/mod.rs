//! What the command-line tests share: running the `slam` binary as a user does.

use std::process::Command;

/// Runs `slam` with `args`: whether it succeeded, its standard output and its standard error.
pub(crate) fn slam(args: &[&str]) -> (bool, String, String) {
    let output = Command::new(env!("CARGO_BIN_EXE_slam")).args(args).output().expect("run slam");
    (
        output.status.success(),
        String::from_utf8_lossy(&output.stdout).into_owned(),
        String::from_utf8_lossy(&output.stderr).into_owned(),
    )
}
