//! For the workspace's tests: where the robot's reference logs are, and a skip that shows.
//!
//! `cargo test` runs each crate's integration tests in that crate's folder, so a relative
//! `AIRPULSE_DIR` would resolve against `crates/<name>/`, not where the user typed it: the
//! folder is resolved against the workspace root instead, and without the variable the
//! tests find `../shared/data/airpulse` beside the workspace by themselves.

use std::ffi::OsString;
use std::io::Write;
use std::path::{Path, PathBuf};

/// The reference logs' folder relative to the workspace root, when `AIRPULSE_DIR` is unset.
pub const DEFAULT_AIRPULSE_DIR: &str = "../shared/data/airpulse";

/// The folder of the real logs for a workspace at `workspace`, from `airpulse_dir` (the
/// variable's value: relative to the workspace root; it must be a folder) or, unset, the
/// default beside the workspace if it is there. `Err` names a value that is not a folder.
pub fn resolve_airpulse_dir(workspace: &Path, airpulse_dir: Option<OsString>) -> Result<Option<PathBuf>, String> {
    match airpulse_dir {
        Some(value) => {
            let dir = workspace.join(PathBuf::from(&value));
            if dir.is_dir() {
                Ok(Some(dir))
            } else {
                Err(format!(
                    "AIRPULSE_DIR={} is not a directory (relative values are read from the workspace root, {})",
                    Path::new(&value).display(),
                    workspace.display()
                ))
            }
        }
        None => Ok(Some(workspace.join(DEFAULT_AIRPULSE_DIR)).filter(|dir| dir.is_dir())),
    }
}

/// The real logs for `test` in the workspace at `workspace`; `None`, with a note that shows
/// even when the test passes, when there are none. Panics on an `AIRPULSE_DIR` that is not a
/// folder: a user who named one meant it.
pub fn airpulse_dir(workspace: &Path, test: &str) -> Option<PathBuf> {
    let dir = resolve_airpulse_dir(workspace, std::env::var_os("AIRPULSE_DIR")).unwrap_or_else(|e| panic!("{e}"));
    if dir.is_none() {
        skipped(
            test,
            &format!("no real logs: AIRPULSE_DIR is unset and {DEFAULT_AIRPULSE_DIR} is not beside the workspace"),
        );
    }
    dir
}

/// Says that (part of) `test` was skipped, and why, on the process's stderr: the test harness
/// captures `eprintln!` of passing tests, and a skip must be seen.
pub fn skipped(test: &str, why: &str) {
    let _ = writeln!(std::io::stderr(), "SKIPPED {test}: {why}");
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn relative_values_resolve_against_the_workspace_and_the_default_is_beside_it() {
        let root = std::env::temp_dir().join(format!("datagen-testing-{}", std::process::id()));
        let workspace = root.join("main");
        let _ = std::fs::remove_dir_all(&root);
        std::fs::create_dir_all(workspace.join("logs")).unwrap();
        // Relative: from the workspace root, whatever the current folder.
        assert_eq!(resolve_airpulse_dir(&workspace, Some("logs".into())), Ok(Some(workspace.join("logs"))));
        // Absolute: as it is.
        let absolute = workspace.join("logs");
        assert_eq!(resolve_airpulse_dir(&workspace, Some(absolute.clone().into())), Ok(Some(absolute)));
        // Not a folder: an error naming the value.
        let error = resolve_airpulse_dir(&workspace, Some("nowhere".into())).unwrap_err();
        assert!(error.contains("AIRPULSE_DIR=nowhere is not a directory"), "{error}");
        // Unset: the default beside the workspace, once it exists.
        assert_eq!(resolve_airpulse_dir(&workspace, None), Ok(None));
        std::fs::create_dir_all(root.join("shared/data/airpulse")).unwrap();
        assert_eq!(resolve_airpulse_dir(&workspace, None), Ok(Some(workspace.join(DEFAULT_AIRPULSE_DIR))));
        std::fs::remove_dir_all(&root).unwrap();
    }
}
