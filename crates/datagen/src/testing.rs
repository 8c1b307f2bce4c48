//! For the workspace's tests: where the robot's reference logs are, a skip that shows, and
//! the commands the README and the guide show ([`documented_commands`]), so that each CLI's
//! tests parse every one of its own and a renamed flag breaks a test, not a user.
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

/// A command line the documentation shows for a program.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DocumentedCommand {
    /// The document and the (first) line of the command, for messages.
    pub place: String,
    /// The program's arguments (without the program).
    pub args: Vec<String>,
}

/// Every `program` command in the ```` ```sh ```` blocks of the README and the guide under
/// `docs/` of the workspace at `workspace` — the dated experiment records excepted, which keep
/// the commands of their day. A command is a line (continued by a trailing `\`) run as
/// `program …`, through a folder (`target/release/program …`) or as
/// `cargo run --release -p program -- …`; its arguments end at a pipe, a redirection or `&&`.
pub fn documented_commands(workspace: &Path, program: &str) -> Vec<DocumentedCommand> {
    let mut documents = vec![workspace.join("README.md")];
    let mut folders = vec![workspace.join("docs")];
    while let Some(folder) = folders.pop() {
        let Ok(entries) = std::fs::read_dir(&folder) else { continue };
        let mut entries: Vec<PathBuf> = entries.filter_map(|e| e.ok().map(|e| e.path())).collect();
        entries.sort();
        for path in entries {
            if path.is_dir() && path.file_name().is_some_and(|n| n != "experiments") {
                folders.push(path);
            } else if path.extension().is_some_and(|e| e == "md") {
                documents.push(path);
            }
        }
    }
    let mut commands = Vec::new();
    for path in documents {
        let Ok(text) = std::fs::read_to_string(&path) else { continue };
        let name = path.strip_prefix(workspace).unwrap_or(&path).display().to_string();
        commands.extend(
            commands_in(&text, program)
                .into_iter()
                .map(|(line, args)| DocumentedCommand { place: format!("{name}:{line}"), args }),
        );
    }
    commands
}

/// Of the `program` commands the documentation shows ([`documented_commands`]), how many there
/// are, and each that the program's parser `P` refuses, as `page:line: program args: why`.
pub fn refused_commands<P: clap::Parser>(workspace: &Path, program: &str) -> (usize, Vec<String>) {
    let commands = documented_commands(workspace, program);
    let refused = commands
        .iter()
        .filter_map(|c| {
            let line = std::iter::once(program.to_owned()).chain(c.args.iter().cloned());
            P::try_parse_from(line).err().map(|e| format!("{}: {program} {}: {}", c.place, c.args.join(" "), e.kind()))
        })
        .collect();
    (commands.len(), refused)
}

/// A step of a Markdown page, in the page's order: what a reader following it writes and runs.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum PageStep {
    /// A ```` ```toml ```` block whose first line is `# PATH`: the file to write (comment and all).
    File { line: usize, path: PathBuf, text: String },
    /// A command line of a ```` ```sh ```` block (continued lines joined; comments left out),
    /// and its words as the shell splits them (`None`: unbalanced quotes).
    Command { line: usize, text: String, words: Option<Vec<String>> },
}

/// The steps of one Markdown text ([`PageStep`]), with their 1-based line numbers.
pub fn page_steps(text: &str) -> Vec<PageStep> {
    #[derive(PartialEq)]
    enum Block {
        Prose,
        Sh,
        Toml,
        Other,
    }
    let (mut steps, mut block) = (Vec::new(), Block::Prose);
    let mut pending: Option<(usize, String)> = None;
    let mut file: Option<(usize, PathBuf, String)> = None;
    for (index, line) in text.lines().enumerate() {
        let trimmed = line.trim();
        if trimmed.starts_with("```") {
            if block == Block::Prose {
                block = match trimmed {
                    "```sh" => Block::Sh,
                    "```toml" => Block::Toml,
                    _ => Block::Other,
                };
            } else {
                if let Some((line, path, text)) = file.take() {
                    steps.push(PageStep::File { line, path, text });
                }
                block = Block::Prose;
            }
            continue;
        }
        match block {
            Block::Toml => match &mut file {
                Some((_, _, text)) => {
                    text.push_str(line);
                    text.push('\n');
                }
                None => match trimmed.strip_prefix("# ").filter(|p| !p.contains(' ') && p.ends_with(".toml")) {
                    Some(path) => file = Some((index + 1, PathBuf::from(path), format!("{line}\n"))),
                    // A block that does not name its file is an example to read, not a step.
                    None => block = Block::Other,
                },
            },
            Block::Sh if pending.is_some() || !(trimmed.is_empty() || trimmed.starts_with('#')) => {
                let (first, mut joined) = pending.take().unwrap_or((index + 1, String::new()));
                joined.push_str(trimmed.trim_end_matches('\\'));
                joined.push(' ');
                if trimmed.ends_with('\\') {
                    pending = Some((first, joined));
                    continue;
                }
                let text = joined.trim_end().to_owned();
                steps.push(PageStep::Command { line: first, words: shlex::split(&text), text });
            }
            _ => {}
        }
    }
    steps
}

/// The `program` commands of one Markdown text, with their 1-based line numbers.
fn commands_in(text: &str, program: &str) -> Vec<(usize, Vec<String>)> {
    page_steps(text)
        .into_iter()
        .filter_map(|step| match step {
            PageStep::Command { line, words: Some(words), .. } => {
                program_arguments(&words, program).map(|args| (line, args))
            }
            _ => None,
        })
        .collect()
}

/// The arguments of `program` in a split command line, if it runs `program` (as `program`,
/// through a folder, or through `cargo run --release -p program --`).
pub fn program_arguments(words: &[String], program: &str) -> Option<Vec<String>> {
    let start = if words.len() > 5 && words[..2] == ["cargo", "run"] {
        let package = words.iter().position(|w| w == "-p")? + 1;
        let separator = words.iter().position(|w| w == "--")?;
        (words.get(package)? == program && separator > package).then_some(separator + 1)?
    } else {
        let first = words.first()?;
        (first == program || first.ends_with(&format!("/{program}"))).then_some(1)?
    };
    let end = words[start..]
        .iter()
        .position(|w| matches!(w.as_str(), "|" | "&&" | ";" | ">" | ">>" | "2>" | "2>&1"))
        .map_or(words.len(), |i| start + i);
    Some(words[start..end].to_vec())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn commands_come_from_sh_blocks_in_every_form_and_stop_at_the_shell() {
        let text = "intro `datagen import x`\n\
                    ```sh\n\
                    # datagen generate --config commented\n\
                    cargo run --release -p datagen -- generate --config configs/datagen.toml\n\
                    datagen replay \\\n  --log 'a b.csv' --out x.csv | head\n\
                    target/release/datagen real --folder ../shared && echo done\n\
                    cargo run --release -p snn-train -- pipeline\n\
                    ```\n\
                    ```\n\
                    datagen usage SYNOPSIS\n\
                    ```\n";
        let commands = commands_in(text, "datagen");
        let args = |words: &[&str]| words.iter().map(|w| (*w).to_owned()).collect::<Vec<_>>();
        assert_eq!(
            commands,
            vec![
                (4, args(&["generate", "--config", "configs/datagen.toml"])),
                (5, args(&["replay", "--log", "a b.csv", "--out", "x.csv"])),
                (7, args(&["real", "--folder", "../shared"])),
            ]
        );
        assert_eq!(commands_in(text, "snn-train"), vec![(8, args(&["pipeline"]))]);
    }

    #[test]
    fn a_page_is_its_named_files_and_its_commands_in_order() {
        let text = "# Title\n\
                    ```toml\n\
                    # configs/my-robot.toml\n\
                    format = \"x\"\n\
                    ```\n\
                    ```toml\n\
                    key = 1\n\
                    ```\n\
                    ```sh\n\
                    # a comment\n\
                    cp a b\n\
                    \n\
                    datagen import \\\n  'a b.csv'\n\
                    echo 'open\n\
                    ```\n";
        let words = |w: &[&str]| Some(w.iter().map(|w| (*w).to_owned()).collect::<Vec<_>>());
        assert_eq!(
            page_steps(text),
            vec![
                PageStep::File {
                    line: 3,
                    path: PathBuf::from("configs/my-robot.toml"),
                    text: "# configs/my-robot.toml\nformat = \"x\"\n".to_owned()
                },
                PageStep::Command { line: 11, text: "cp a b".to_owned(), words: words(&["cp", "a", "b"]) },
                PageStep::Command {
                    line: 13,
                    text: "datagen import  'a b.csv'".to_owned(),
                    words: words(&["datagen", "import", "a b.csv"])
                },
                PageStep::Command { line: 15, text: "echo 'open".to_owned(), words: None },
            ]
        );
    }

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
