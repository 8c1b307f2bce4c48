//! Runs a documentation page as a reader would: its named TOML blocks written where they say,
//! its shell lines run in order in a sandbox (a copy of `configs/`), `datagen` in process (its
//! CLI is in its library) and `snn-train` as the binary, each after the shell's expansion
//! (variables set by earlier lines, globs, quotes). Long runs get small `--set` overrides
//! ([`speed_overrides`]); nothing else of the page is changed. A test binary using this owns
//! the process's current folder (datagen's relative paths): one test per file.

use std::path::{Path, PathBuf};
use std::process::Command;

use clap::Parser;
use datagen::testing::{PageStep, page_steps, program_arguments};

pub fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..").canonicalize().unwrap()
}

/// A kind of command that cannot run inside the tests, and why.
pub struct NotRun {
    /// Matches a command line containing this text.
    pub contains: &'static str,
    pub why: &'static str,
}

/// What a page did.
#[derive(Debug, Default)]
pub struct PageRun {
    pub files: usize,
    /// The command lines run, as the page shows them.
    pub ran: Vec<String>,
    /// The command lines not run, and why.
    pub not_run: Vec<(String, &'static str)>,
}

/// A reader working through pages in one sandbox.
pub struct Reader {
    pub sandbox: PathBuf,
    /// Shell variables set by earlier lines (`A=../shared/data/airpulse`).
    assignments: Vec<String>,
}

/// Small settings for the long runs, by program and subcommand: the same steps on a few
/// minutes of data, a few batches and short evaluation flights.
fn speed_overrides(program: &str, args: &[String]) -> Vec<String> {
    let sets = |pairs: &[&str]| pairs.iter().flat_map(|p| ["--set".to_owned(), (*p).to_owned()]).collect();
    let training =
        ["epochs=1", "max_batches_per_epoch=2", "batch_size=4", "data.window_steps=400", "data.stride_steps=400"];
    let data = ["flight_duration_s=30.0", "demonstration_minutes=1.0", "synthetic_minutes=1.5"];
    match (program, args.first().map(String::as_str)) {
        ("datagen", Some("generate")) => sets(&data),
        ("datagen", Some("calibrate")) => vec!["--flights".to_owned(), "1".to_owned()],
        ("snn-train", Some("--config")) => sets(&training),
        ("snn-train", Some("pipeline")) => {
            let list = |items: &[&str]| items.iter().map(|t| format!("{t:?}")).collect::<Vec<_>>().join(", ");
            sets(&[
                &format!("datagen_overrides=[{}]", list(&data)),
                &format!("training_overrides=[{}]", list(&training)),
                "real_training.warm_start.epochs=1",
                "real_training.warm_start.fine_tune_epochs=1",
                "evaluation.flights=1",
                "evaluation.flight_s=15.0",
                "evaluation.hover_s=5.0",
                "evaluation.segment_s=5.0",
                "evaluation.sweep_hz=[2.0, 4.0]",
            ])
        }
        _ => Vec::new(),
    }
}

/// Runs `datagen` in process with `args`; `Err` is its error line.
pub fn datagen(args: &[String]) -> Result<(), String> {
    let cli = datagen::cli::Cli::try_parse_from(std::iter::once("datagen".to_owned()).chain(args.iter().cloned()))
        .map_err(|e| e.to_string())?;
    datagen::cli::run(cli).map_err(|e| e.to_string())
}

/// Copies the files of `from` (not its folders) into `to`.
pub fn copy_files(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let path = entry.unwrap().path();
        if path.is_file() {
            std::fs::copy(&path, to.join(path.file_name().unwrap())).unwrap();
        }
    }
}

impl Reader {
    /// A sandbox at `sandbox` (emptied) with a copy of the repository's `configs/`, made the
    /// current folder.
    pub fn new(sandbox: PathBuf) -> Reader {
        let _ = std::fs::remove_dir_all(&sandbox);
        copy_files(&repo().join("configs"), &sandbox.join("configs"));
        std::env::set_current_dir(&sandbox).unwrap();
        Reader { sandbox, assignments: Vec::new() }
    }

    /// The words of a command line after the shell's expansion, with the earlier lines'
    /// variables.
    fn expand(&self, place: &str, text: &str) -> Vec<String> {
        let output = self.sh(&format!("set -- {text}\nprintf '%s\\0' \"$@\""));
        assert!(output.status.success(), "{place}: the shell cannot expand {text:?}");
        let words = String::from_utf8(output.stdout).unwrap();
        words.split_terminator('\0').map(str::to_owned).collect()
    }

    /// Works through `page` (relative to the repository): every named file written, every
    /// command run but those `not_run` matches. Panics, naming the page's line, at the first
    /// step that fails.
    pub fn run_page(&mut self, page: &str, not_run: &[NotRun]) -> PageRun {
        let text = std::fs::read_to_string(repo().join(page)).unwrap();
        let mut run = PageRun::default();
        for step in page_steps(&text) {
            match step {
                PageStep::File { line, path, text } => {
                    assert!(path.starts_with("configs"), "{page}:{line}: a file outside configs/: {}", path.display());
                    std::fs::write(self.sandbox.join(&path), text).unwrap();
                    run.files += 1;
                }
                PageStep::Command { line, text, words } => {
                    let place = format!("{page}:{line}");
                    let words = words.unwrap_or_else(|| panic!("{place}: the shell cannot split {text:?}"));
                    if let Some(rule) = not_run.iter().find(|r| text.contains(r.contains)) {
                        run.not_run.push((text, rule.why));
                        continue;
                    }
                    if let [word] = words.as_slice()
                        && word
                            .split_once('=')
                            .is_some_and(|(name, _)| name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_'))
                    {
                        self.assignments.push(text.clone());
                    } else if words.iter().any(|w| matches!(w.as_str(), "|" | "&&" | ";" | ">" | ">>" | "2>")) {
                        self.shell(&place, &text);
                    } else {
                        self.command(&place, &text);
                    }
                    run.ran.push(text);
                }
            }
        }
        run
    }

    /// `script` run by `sh` in the sandbox, after the earlier lines' variables.
    fn sh(&self, script: &str) -> std::process::Output {
        let script = format!("{}\n{script}", self.assignments.join("\n"));
        Command::new("sh").args(["-c", &script]).current_dir(&self.sandbox).output().unwrap()
    }

    /// A line that is not a plain command: run by the shell.
    fn shell(&self, place: &str, text: &str) {
        let output = self.sh(text);
        assert!(output.status.success(), "{place}: {text}: {}", String::from_utf8_lossy(&output.stderr));
    }

    /// A plain command: `datagen` or `snn-train` with the speed overrides, anything else by
    /// the shell.
    fn command(&self, place: &str, text: &str) {
        let words = self.expand(place, text);
        if let Some(mut args) = program_arguments(&words, "datagen") {
            args.extend(speed_overrides("datagen", &args));
            if let Err(e) = datagen(&args) {
                panic!("{place}: datagen {}: {e}", args.join(" "));
            }
        } else if let Some(mut args) = program_arguments(&words, "snn-train") {
            args.extend(speed_overrides("snn-train", &args));
            let output =
                Command::new(env!("CARGO_BIN_EXE_snn-train")).args(&args).current_dir(&self.sandbox).output().unwrap();
            assert!(
                output.status.success(),
                "{place}: snn-train {}: {}\n{}",
                args.join(" "),
                String::from_utf8_lossy(&output.stderr),
                String::from_utf8_lossy(&output.stdout)
            );
        } else {
            self.shell(place, text);
        }
    }
}
