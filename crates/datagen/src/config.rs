//! TOML configs: strict parsing (unknown keys refused) with errors that name the key,
//! `extends = "base.toml"` to start from another config (tables merge key by key, other
//! values replace), and `--set key.path=value` overrides from the command line.

use std::path::Path;

use serde::de::DeserializeOwned;

use crate::error::{Error, Result};

/// Reads `path` as `T`, after applying `overrides` (`dotted.key=toml-value`).
pub fn load<T: DeserializeOwned>(path: &Path, overrides: &[String]) -> Result<T> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    parse(path, &text, overrides)
}

/// Parses `text` (read from `path`) as `T`, after applying `overrides`.
pub fn parse<T: DeserializeOwned>(path: &Path, text: &str, overrides: &[String]) -> Result<T> {
    if overrides.is_empty() && !text.contains("extends") {
        return toml::from_str(text).map_err(|e| toml_error(path, text, &e));
    }
    let mut table = parse_table(path, text, 0)?;
    for assignment in overrides {
        apply_override(path, &mut table, assignment)?;
    }
    toml::Value::Table(table).try_into().map_err(|e: toml::de::Error| {
        Error::file(path, format!("{} (in the config merged from `extends` and --set)", e.message()))
    })
}

/// The config at `path` as the program sees it — `extends` chain merged, `overrides`
/// applied — written back as TOML: equal texts mean equal configs, whatever files they
/// were spread over (the pipeline hashes it to tell whether a stage's inputs changed).
pub fn canonical(path: &Path, overrides: &[String]) -> Result<String> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let mut table = parse_table(path, &text, 0)?;
    for assignment in overrides {
        apply_override(path, &mut table, assignment)?;
    }
    toml::to_string(&table).map_err(|e| Error::file(path, format!("cannot write the merged config back: {e}")))
}

/// The table of `text` with its `extends` chain merged in.
fn parse_table(path: &Path, text: &str, depth: usize) -> Result<toml::Table> {
    let mut table: toml::Table = toml::from_str(text).map_err(|e| toml_error(path, text, &e))?;
    let Some(base) = table.remove("extends") else { return Ok(table) };
    let Some(base) = base.as_str() else {
        return Err(Error::key(path, "extends", "expected the path of a base config (a string)"));
    };
    if depth >= 8 {
        return Err(Error::key(path, "extends", "chain of more than 8 configs (a loop?)"));
    }
    let base_path = path.parent().unwrap_or(Path::new(".")).join(base);
    let base_text = std::fs::read_to_string(&base_path).map_err(|e| Error::io(&base_path, e))?;
    let mut merged = parse_table(&base_path, &base_text, depth + 1)?;
    // Paths are relative to the file that sets them: a base in another folder has its paths
    // made absolute (a base in the same folder needs nothing, and stays portable).
    let base_folder = base_path.parent().unwrap_or(Path::new("."));
    if base_folder != path.parent().unwrap_or(Path::new(".")) {
        let base_folder = std::path::absolute(base_folder).map_err(|e| Error::io(base_folder, e))?;
        for key in PATH_KEYS {
            anchor(&mut merged, key, &base_folder);
        }
    }
    merge(&mut merged, table);
    Ok(merged)
}

/// Makes the relative path at dotted `key` of `table` relative to `folder` instead.
fn anchor(table: &mut toml::Table, key: &str, folder: &Path) {
    let mut parts = key.split('.').peekable();
    let mut table = table;
    while let Some(part) = parts.next() {
        if parts.peek().is_some() {
            match table.get_mut(part) {
                Some(toml::Value::Table(inner)) => table = inner,
                _ => return,
            }
        } else if let Some(toml::Value::String(value)) = table.get_mut(part)
            && Path::new(value.as_str()).is_relative()
        {
            *value = folder.join(&*value).to_string_lossy().into_owned();
        }
    }
}

/// Keys (dotted) that hold file paths, in the configs of datagen and snn-train (training
/// and pipeline configs).
const PATH_KEYS: &[&str] = &[
    "stack",
    "out",
    "data.dataset",
    "datagen",
    "mapping",
    "real_training.synthetic",
    "real_logs",
    "networks.estimator",
    "networks.pitch_controller",
    "networks.yaw_controller",
    "networks.pwm_controller",
    "networks.ann_estimator",
    "networks.ann_pitch_controller",
    "networks.ann_yaw_controller",
];

fn merge(base: &mut toml::Table, over: toml::Table) {
    for (key, value) in over {
        match (base.get_mut(&key), value) {
            (Some(toml::Value::Table(inner)), toml::Value::Table(value)) => merge(inner, value),
            (_, value) => {
                base.insert(key, value);
            }
        }
    }
}

fn apply_override(path: &Path, table: &mut toml::Table, assignment: &str) -> Result<()> {
    let Some((key, value)) = assignment.split_once('=') else {
        return Err(Error::key(path, assignment, "override must look like `key.path=value`"));
    };
    let key = key.trim();
    let value: toml::Table = toml::from_str(&format!("value = {}", value.trim()))
        .map_err(|_| Error::key(path, key, format!("override value {value:?} is not a TOML value")))?;
    let value = value["value"].clone();
    let mut parts: Vec<&str> = key.split('.').collect();
    let leaf = parts.pop().unwrap_or_default();
    // Missing tables and keys are created: a misspelt one is refused afterwards as an
    // unknown field, like in a file.
    let mut current = table;
    for part in parts {
        let entry = current.entry(part.to_owned()).or_insert_with(|| toml::Value::Table(toml::Table::new()));
        current = match entry {
            toml::Value::Table(inner) => inner,
            _ => return Err(Error::key(path, key, format!("`{part}` is a value, not a table"))),
        };
    }
    current.insert(leaf.to_owned(), value);
    Ok(())
}

fn toml_error(path: &Path, text: &str, error: &toml::de::Error) -> Error {
    let message = error.message().to_owned();
    match error.span() {
        Some(span) => {
            let line = text[..span.start.min(text.len())].matches('\n').count() as u64 + 1;
            Error::line(path, line, None, message)
        }
        None => Error::file(path, message),
    }
}
