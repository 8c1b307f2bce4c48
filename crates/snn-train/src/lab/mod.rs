//! The lab: the application that runs experiments with the training library — one
//! command (`snn-train pipeline`) from flight data to a validated onboard controller.
//! [`pipeline`] generates the dataset, trains the networks and exports the cascades (all
//! through the library), then [`evaluation`] flies the exported artifacts through
//! snn-infer's runtimes — offline over held-out flights and real logs, closed loop in the
//! simulator against the baseline stack — [`onboard`] measures their per-step cost and
//! footprint on this host, and [`report`] writes the tables and the [`plot`]s ([`stage`]:
//! what each stage of the run did, for the pipeline and its report; [`seeds`]: the
//! pipeline's figures over several seeds).
//!
//! The lab uses the training library and never the other way round: no library module
//! imports from `lab` (the CLI, `src/main.rs`, calls both).

pub mod evaluation;
pub mod onboard;
pub mod pipeline;
pub mod plot;
pub mod report;
pub mod results;
pub mod seeds;
pub mod stage;
