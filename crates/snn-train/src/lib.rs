//! Spiking networks for flight control, trained by backpropagation through time.

pub mod config;
pub mod dataset;
pub mod error;
pub mod fused;
pub mod kernel;
pub mod loss;
pub mod model;
pub mod neuron;
pub mod train;
