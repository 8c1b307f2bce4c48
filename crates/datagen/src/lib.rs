//! Flight data for the spiking controllers: the canonical flight-log format, import of
//! recorded logs, and replay of the baseline flight stack (from `snn-infer`) over them.
//!
//! The `datagen` binary is a thin CLI over this library.

pub mod atomic;
pub mod augment;
pub mod calibration;
pub mod cli;
pub mod config;
pub mod cpg_fit;
pub mod dataset;
pub mod error;
pub mod harness;
pub mod hash;
pub mod import;
pub mod imu;
pub mod log;
pub mod mapping;
pub mod metrics;
pub mod real;
pub mod replay;
pub mod residual;
pub mod scenario;
pub mod simulator;
pub mod spectral;
pub mod testing;
pub mod units;
pub mod unwrap;
pub mod validation;
pub mod wingbeat;

pub use error::{Error, Result};
