//! Spiking networks for flight control, trained by backpropagation through time.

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
pub mod dataset;
pub mod error;
pub mod evaluation;
pub mod export;
pub mod fused;
pub mod kernel;
pub mod loss;
pub mod model;
pub mod neuron;
pub mod onboard;
pub mod pipeline;
pub mod plot;
pub mod report;
pub mod simd;
pub mod train;
