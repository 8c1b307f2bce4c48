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

/// The folder of the real AirPulse logs, from `AIRPULSE_DIR`; `None` (with a loud note)
/// when it is not set, so that tests depending on it are skipped visibly.
pub fn airpulse_dir(test: &str) -> Option<PathBuf> {
    match std::env::var_os("AIRPULSE_DIR") {
        Some(dir) => {
            let dir = PathBuf::from(dir);
            assert!(dir.is_dir(), "AIRPULSE_DIR={} is not a directory", dir.display());
            Some(dir)
        }
        None => {
            // Straight to the stderr handle: the test harness captures `eprintln!`, and a
            // skip must be seen.
            use std::io::Write;
            let _ = writeln!(
                std::io::stderr(),
                "SKIPPED {test}: AIRPULSE_DIR is not set (.ci/run sets it to ../shared/data/airpulse)"
            );
            None
        }
    }
}
pub mod synthetic;
