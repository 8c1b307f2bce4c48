//! TOML configs: strict parsing (unknown keys refused) with errors that name the key, and
//! `--set key.path=value` overrides from the command line.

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
    if overrides.is_empty() {
        return toml::from_str(text).map_err(|e| toml_error(path, text, &e));
    }
    let mut table: toml::Table = toml::from_str(text).map_err(|e| toml_error(path, text, &e))?;
    for assignment in overrides {
        apply_override(path, &mut table, assignment)?;
    }
    toml::Value::Table(table)
        .try_into()
        .map_err(|e: toml::de::Error| Error::file(path, format!("after --set overrides: {}", e.message())))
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
