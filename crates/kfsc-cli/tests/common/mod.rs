//! Helpers shared by the CLI's integration tests: run the built `kfsc`, a fresh scratch
//! folder per test, and assertions on its exit status and messages. (Each test binary
//! uses a subset, hence the `dead_code` allowance.)
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// Runs the `kfsc` binary of this build with `args`.
pub fn kfsc(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_kfsc")).args(args).output().expect("run kfsc")
}

/// An empty folder `name` under the target's test scratch space.
pub fn scratch(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// `dir/name` as a string argument.
pub fn path(dir: &Path, name: &str) -> String {
    dir.join(name).display().to_string()
}

/// The stdout of a run that must succeed.
#[track_caller]
pub fn ok(out: &Output) -> String {
    assert!(out.status.success(), "kfsc failed: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout.clone()).unwrap()
}

/// A run that must fail with exit `code` and a message containing `needle`.
#[track_caller]
pub fn bad(out: &Output, code: i32, needle: &str) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(code), "stderr: {err}");
    assert!(err.contains(needle), "expected {needle:?} in: {err}");
}
