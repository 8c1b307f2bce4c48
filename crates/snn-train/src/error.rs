//! Errors: the same one-line, location-naming error as datagen.

pub use datagen::error::{Error, Location, Result};
