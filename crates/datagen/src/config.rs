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
    // Paths are relative to the file that sets them: anchor the base's to its folder.
    for key in PATH_KEYS {
        if let Some(toml::Value::String(value)) = merged.get_mut(*key) {
            let anchored = base_path.parent().unwrap_or(Path::new(".")).join(&*value);
            *value = anchored.to_string_lossy().into_owned();
        }
    }
    merge(&mut merged, table);
    Ok(merged)
}

/// Top-level keys that hold file paths.
const PATH_KEYS: &[&str] = &["stack"];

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
    let mut current = table;
    for part in parts {
        current = match current.get_mut(part) {
            Some(toml::Value::Table(inner)) => inner,
            _ => {
                return Err(Error::key(path, key, format!("no table `{part}` in the config to override")));
            }
        };
    }
    if !current.contains_key(leaf) {
        return Err(Error::key(path, key, "no such key in the config to override"));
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
