//! Training lands with the snn-train issue; this crate only reserves its place in the workspace.
