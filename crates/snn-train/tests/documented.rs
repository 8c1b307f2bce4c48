//! Every command the README and the guide show, run as a reader would ([`docs::Reader`]): the
//! pages in an order in which each finds what earlier ones made, in one sandbox beside the
//! real logs (`../shared/data/airpulse`, which most pages use), with small `--set` overrides
//! on the long runs. What cannot run inside the tests ([`NOT_RUN`]: toolchain installs, the
//! firmware builds and flashing, the test command itself, clients of other projects) is
//! listed with its reason; every other command runs, so a renamed flag or a missing input
//! breaks this test, not a user. The walk-through page has a test of its own
//! (`walkthrough.rs`).

#[path = "common/docs.rs"]
mod docs;

use docs::{NotRun, Reader, repo};

/// The pages in the order a reader can follow them (each finds what the ones before made).
const PAGES: [&str; 16] = [
    "docs/cli/datagen-generate.md",
    "docs/cli/datagen-import.md",
    "docs/cli/datagen-replay.md",
    "docs/cli/datagen-real.md",
    "docs/cli/datagen-calibrate.md",
    "docs/cli/snn-train.md",
    "docs/cli/snn-train-export.md",
    "README.md",
    "docs/cli/snn-train-pipeline.md",
    "docs/cli/snn-train-evaluate.md",
    "docs/cli/snn-train-sensitivity.md",
    "docs/cli/snn-train-results.md",
    "docs/cli/snn-train-tradeoff.md",
    "docs/cli/snn-train-import-nir.md",
    "docs/bring-your-own-network.md",
    "docs/deploy.md",
];

/// Commands that cannot run inside `cargo test`, and why.
const NOT_RUN: [NotRun; 9] = [
    NotRun { contains: "cargo test", why: "tests inside the tests (CI runs the test command)" },
    NotRun { contains: "cargo build", why: "a build inside the tests' build (.ci/run builds the firmware)" },
    NotRun { contains: "cargo run-", why: "firmware on QEMU or the robot (.ci/run runs the QEMU firmware)" },
    NotRun { contains: "cargo +esp", why: "the Xtensa toolchain for the S3 is not available here" },
    NotRun { contains: "cargo install", why: "installs tools" },
    NotRun { contains: "rustup", why: "installs toolchains (.ci/run does)" },
    NotRun { contains: "apt-get", why: "installs system packages (.ci/run does)" },
    NotRun { contains: "cd firmware", why: "the firmware builds (.ci/run builds them)" },
    NotRun {
        contains: "NIR_PYTHON",
        why: "the NIR clients' Python environment (scripts/nir-clients.sh; the export tests run them)",
    },
];

/// What a network from another framework needs: a file this project does not have.
const FOREIGN: NotRun =
    NotRun { contains: "my-est.toml", why: "a network trained in snnTorch or Norse (the NIR tests import theirs)" };

#[test]
fn every_documented_command_runs() {
    let Some(airpulse) = datagen::testing::airpulse_dir(&repo(), "every_documented_command_runs") else { return };
    let root = std::env::temp_dir().join(format!("snn-train-documented-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    // The sandbox sits where a checkout does: `../shared/data/airpulse` beside it.
    std::fs::create_dir_all(root.join("shared/data")).unwrap();
    std::os::unix::fs::symlink(&airpulse, root.join("shared/data/airpulse")).unwrap();
    let mut reader = Reader::new(root.join("main"));
    // `results` writes the README's headline and the results page: the reader's own copies.
    std::fs::copy(repo().join("README.md"), reader.sandbox.join("README.md")).unwrap();
    docs::copy_files(&repo().join("docs"), &reader.sandbox.join("docs"));

    let pages = documented_pages();
    for page in &pages {
        assert!(PAGES.contains(&page.as_str()), "{page} shows commands: give it its place in PAGES");
    }
    let rules: Vec<NotRun> = NOT_RUN.into_iter().chain([FOREIGN]).collect();
    let (mut ran, mut not_run) = (0, Vec::new());
    for page in PAGES {
        let run = reader.run_page(page, &rules);
        ran += run.ran.len();
        not_run.extend(run.not_run.into_iter().map(|(text, why)| format!("{page}: {text} ({why})")));
    }
    datagen::testing::skipped("every_documented_command_runs", &format!("not run:\n  {}", not_run.join("\n  ")));
    for rule in &rules {
        assert!(not_run.iter().any(|n| n.contains(rule.why)), "the rule for {:?} matches no command", rule.contains);
    }
    assert!(ran >= 30, "only {ran} commands ran");
    std::env::set_current_dir(repo()).unwrap();
    std::fs::remove_dir_all(&root).unwrap();
}

/// The pages of the README and the guide that show a command, the walk-through and the dated
/// records aside.
fn documented_pages() -> Vec<String> {
    let mut pages = std::collections::BTreeSet::new();
    for program in ["datagen", "snn-train", "cargo", "rustup"] {
        for command in datagen::testing::documented_commands(&repo(), program) {
            pages.insert(command.place.rsplit_once(':').unwrap().0.to_owned());
        }
    }
    pages.remove("docs/train-on-your-robot.md");
    pages.into_iter().collect()
}
