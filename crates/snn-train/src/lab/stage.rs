//! A stage of a pipeline run: what it did this run and how long it took. The pipeline
//! records them; the report shows them.

/// What a stage did in this run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// Inputs unchanged since it last finished.
    Skipped,
    /// Interrupted earlier with the same inputs; finished now.
    Resumed,
    /// Run from scratch (first run, or its inputs changed).
    Ran,
}

impl Outcome {
    pub fn describe(self) -> &'static str {
        match self {
            Outcome::Skipped => "unchanged, skipped",
            Outcome::Resumed => "resumed",
            Outcome::Ran => "ran",
        }
    }
}

/// One stage of a run.
#[derive(Debug, Clone, PartialEq)]
pub struct StageRecord {
    pub name: String,
    pub outcome: Outcome,
    pub wall_s: f64,
}
