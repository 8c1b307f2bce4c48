//! The report's tables: rows of scored signals, a column per flyer, and the instances
//! (pitch-offset, yaw-offset) of each kind of network that fill the columns.

use serde::{Deserialize, Serialize};

use super::metrics::{Measure, Signal, Stat};
use crate::deployment::Deployed;

/// One table of the report: rows of signals, a column per flyer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Table {
    pub title: String,
    pub note: String,
    pub columns: Vec<String>,
    /// What every cell's segments were reduced to.
    pub measure: Measure,
    pub rows: Vec<TableRow>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TableRow {
    pub group: String,
    pub task: String,
    pub signal: String,
    pub cells: Vec<Option<Stat>>,
}

impl TableRow {
    pub(super) fn new(group: &str, signal: Signal, cells: impl Iterator<Item = Option<Stat>>) -> TableRow {
        TableRow {
            group: group.to_owned(),
            task: signal.task().to_owned(),
            signal: signal.label().to_owned(),
            cells: cells.collect(),
        }
    }
}

/// The pitch-offset and yaw-offset instances of one kind of network.
#[derive(Debug, Clone, Copy)]
pub struct Instances<'a> {
    pub pitch: &'a Deployed,
    pub yaw: Option<&'a Deployed>,
}

pub(super) fn instance_signals(yaw: bool) -> Vec<Signal> {
    let mut signals = Signal::ESTIMATION.to_vec();
    signals.push(if yaw { Signal::YawOffset } else { Signal::PitchOffset });
    signals
}
