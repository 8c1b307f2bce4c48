//! Spiking networks for flight control, trained by backpropagation through time.
//!
//! Two halves:
//!
//! - **The training library**: the networks ([`model`], their neurons in [`neuron`]),
//!   the fused recurrent kernels they run on ([`kernel`], wrapped as autodiff operations
//!   in [`fused`]), the windows they learn from ([`dataset`]), the loss ([`loss`]) and training
//!   for robustness to sensor-resolution perturbations ([`contraction`]),
//!   training by BPTT with its checkpoints ([`train`]) and run configs ([`config`]),
//!   export to the snn-infer artifact with its parity proof ([`export`]; in fixed point through
//!   [`quantize`]), NIR graphs in and out ([`nir`]), and a cascade as
//!   deployed ([`deployment`]: an exported artifact loaded and checked, and the one
//!   constructor of its onboard networks).
//! - **The lab** ([`lab`]): the application that runs experiments with the library — the
//!   `snn-train pipeline` from flight data to a validated onboard controller, the
//!   evaluation of the exported artifacts, their onboard cost, and the report with its
//!   plots. The lab uses the library; the library never uses the lab.
//!
//! The `snn-train` binary (`src/main.rs`) is a thin CLI over both.

/// Keeps freed large buffers in the heap for reuse. A training step allocates and frees
/// dozens of sequence-sized buffers (~50 MB at B = 32, T = 2500); above glibc's mmap
/// threshold each would be a fresh mapping whose pages fault in one by one, which costs a
/// fifth of a step. Call once at start-up (the CLI and the benchmarks do).
pub fn keep_large_allocations() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only changes allocator parameters; no allocation is in flight here.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 1 << 30);
        libc::mallopt(libc::M_TRIM_THRESHOLD, i32::MAX);
    }
}

pub mod config;
pub mod contraction;
pub mod dataset;
pub mod deployment;
pub mod error;
pub mod export;
pub mod fused;
pub mod kernel;
pub mod lab;
pub mod loss;
pub mod model;
pub mod neuron;
pub mod nir;
pub mod prune;
pub mod quantize;
pub mod simd;
pub mod train;
