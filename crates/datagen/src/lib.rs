//! Flight data for the spiking controllers: the canonical flight-log format, import of
//! recorded logs, and replay of the baseline flight stack (from `snn-infer`) over them.
//!
//! The `datagen` binary is a thin CLI over this library.

pub mod atomic;
pub mod config;
pub mod cpg_fit;
pub mod error;
pub mod import;
pub mod log;
pub mod mapping;
pub mod metrics;
pub mod replay;
pub mod units;
pub mod unwrap;

pub use error::{Error, Result};
