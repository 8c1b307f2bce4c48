//! Shared by the integration tests: repository paths and scratch directories.
#![allow(dead_code)]

use std::path::PathBuf;

/// The repository root.
pub fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// A config file of the repository.
pub fn config(name: &str) -> PathBuf {
    repo().join("configs").join(name)
}

/// A fresh scratch directory for one test.
pub fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("datagen-test-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The folder of the real AirPulse logs ([`datagen::testing::airpulse_dir`]); `None`, with a
/// note that shows, when there are none, so that tests depending on them are skipped visibly.
pub fn airpulse_dir(test: &str) -> Option<PathBuf> {
    datagen::testing::airpulse_dir(&repo(), test)
}
pub mod synthetic;
