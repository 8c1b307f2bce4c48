//! After import, every mapped onboard column is compared with the replayed stack, because a
//! recorded column's name does not say what it holds (a column named for pitch can carry a
//! yaw quantity in another experiment or firmware build).
//!
//! Each check is a *stage* replay ([`crate::replay`]): the block is fed the logged values
//! of its inputs, so a column is judged by itself. Madgwick roll and pitch ← the logged
//! IMU; RLS slow means ← the logged attitude;
//! PID offsets ← the logged references and RLS pitch / yaw (this checks the references
//! too: a reference is an input, seen only through the offset computed from it); pulses ←
//! the logged offsets, through the offset CPG fitted to the pulses (offset-CPG experiments
//! only). A column further than the mapping's `expected_rmse` from its replay is a
//! mismatch; the other recorded columns the mapping knows of the same kind, and the other
//! replayed quantities, are then tried, and the best one within the expected error is
//! named as what the column agrees with instead. A block whose input column is a mismatch
//! is not checked.

use std::fmt;

use snn_infer::stack::StackConfig;

use crate::cpg_fit::CpgFit;
use crate::log::{Column, FlightLog};
use crate::mapping::{ExpectedRmse, PidChannel};
use crate::metrics::{Agreement, agreement};
use crate::replay::{compared_rows, flapping_rows, replay_stages};

/// A recorded column on the canonical log's rows, scaled as the mapping maps it to
/// `target` (NaN where it has no sample).
#[derive(Debug, Clone, PartialEq)]
pub struct Recorded {
    pub column: String,
    pub target: Column,
    pub values: Vec<f32>,
}

/// Something a column agrees with.
#[derive(Debug, Clone, PartialEq)]
pub struct Match {
    /// In words, e.g. "the replayed pitch_rls_deg agrees with LRS_roll".
    pub what: String,
    pub agreement: Agreement,
}

#[derive(Debug, Clone, PartialEq)]
pub enum Verdict {
    Agrees,
    /// Beyond the expected error; what it agrees with instead, if anything does.
    Mismatch {
        instead: Option<Match>,
    },
    /// Why it could not be compared.
    NotChecked(String),
}

/// One mapped onboard column against the replay.
#[derive(Debug, Clone, PartialEq)]
pub struct Check {
    pub column: Column,
    /// The recorded column it was imported from.
    pub recorded: String,
    /// What it was compared with.
    pub against: String,
    pub agreement: Option<Agreement>,
    pub expected_rmse: f64,
    pub verdict: Verdict,
}

impl Check {
    /// A mapped column that could not be compared, and why.
    fn not_checked(column: Column, recorded: &str, expected_rmse: f64, why: String) -> Check {
        Check {
            column,
            recorded: recorded.to_owned(),
            against: String::new(),
            agreement: None,
            expected_rmse,
            verdict: Verdict::NotChecked(why),
        }
    }

    pub fn is_mismatch(&self) -> bool {
        matches!(self.verdict, Verdict::Mismatch { .. })
    }
}

impl fmt::Display for Check {
    /// One line: the column, its agreement and, for a mismatch, what it agrees with instead.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "column `{}` ({})", self.recorded, self.column.name())?;
        let unit = if self.column.name().ends_with("_us") { " µs" } else { "°" };
        match (&self.verdict, &self.agreement) {
            (Verdict::NotChecked(why), _) => write!(f, ": not checked ({why})"),
            (verdict, Some(a)) => {
                let relation = if *verdict == Verdict::Agrees { "within" } else { "beyond" };
                write!(
                    f,
                    ": RMSE {:.3}{unit} {relation} the expected {}{unit} ({}, {})",
                    a.rmse,
                    self.expected_rmse,
                    self.against,
                    correlation(a)
                )?;
                match verdict {
                    Verdict::Mismatch { instead: Some(m) } => {
                        let a = &m.agreement;
                        write!(f, "; instead {} (RMSE {:.3}{unit}, {})", m.what, a.rmse, correlation(a))
                    }
                    Verdict::Mismatch { instead: None } => write!(f, "; nothing the mapping knows agrees with it"),
                    _ => Ok(()),
                }
            }
            (_, None) => write!(f, ": no rows compared"),
        }
    }
}

fn correlation(a: &Agreement) -> String {
    a.correlation.map_or_else(|| "r —".to_owned(), |r| format!("r {r:.4}"))
}

/// The checks of one imported log.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Validation {
    pub checks: Vec<Check>,
}

impl Validation {
    pub fn mismatches(&self) -> impl Iterator<Item = &Check> {
        self.checks.iter().filter(|c| c.is_mismatch())
    }

    /// No mapped column disagrees with the replay.
    pub fn fits(&self) -> bool {
        self.mismatches().next().is_none()
    }

    /// Columns that agree.
    pub fn agreeing(&self) -> usize {
        self.checks.iter().filter(|c| c.verdict == Verdict::Agrees).count()
    }

    /// "5 columns agree" or the mismatches, joined by "; ".
    pub fn summary(&self) -> String {
        if self.fits() {
            format!("{} columns agree", self.agreeing())
        } else {
            self.mismatches().map(Check::to_string).collect::<Vec<_>>().join("; ")
        }
    }
}

/// The kinds of onboard column, each checked its own way.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Attitude,
    Rls,
    Reference,
    Offset,
    Pulse,
}

fn kind(column: Column) -> Option<Kind> {
    match column {
        Column::Roll | Column::Pitch => Some(Kind::Attitude),
        Column::PitchRls | Column::RollRls => Some(Kind::Rls),
        Column::RefPitch | Column::RefYaw => Some(Kind::Reference),
        Column::OffsetPitch | Column::OffsetYaw => Some(Kind::Offset),
        Column::PwmLeft | Column::PwmRight => Some(Kind::Pulse),
        _ => None,
    }
}

/// Is `column` one the validation checks?
pub fn is_checked(column: Column) -> bool {
    kind(column).is_some()
}

/// What is known to the checks: the log, its mapped columns' recorded names, and every
/// recorded column the mapping maps to a checked kind (the candidates for "instead").
pub struct Inputs<'a> {
    pub log: &'a FlightLog,
    /// Mapped canonical column → recorded column.
    pub mapped: &'a [(Column, String)],
    pub sources: &'a [Recorded],
    pub expected: &'a ExpectedRmse,
    /// The offset CPG fitted to the pulses, for offset-CPG experiments.
    pub cpg: Option<&'a CpgFit>,
}

impl Inputs<'_> {
    fn recorded(&self, column: Column) -> Option<&str> {
        self.mapped.iter().find(|(c, _)| *c == column).map(|(_, r)| r.as_str())
    }

    /// Recorded columns of `column`'s kind other than the one mapped to it.
    fn alternatives(&self, column: Column) -> impl Iterator<Item = &Recorded> {
        let mapped = self.recorded(column);
        self.sources.iter().filter(move |s| kind(s.target) == kind(column) && Some(s.column.as_str()) != mapped)
    }
}

/// Compares every mapped onboard column of `inputs.log` with the stack replayed by
/// `stack` (its PID gains those of this flight).
pub fn validate(inputs: &Inputs, stack: &StackConfig) -> Validation {
    let log = inputs.log;
    let rows = compared_rows(log);
    let stages = replay_stages(log, stack);
    let mut checks: Vec<Check> = Vec::new();
    // Roll and pitch, which the accelerometer observes; the heading drifts with the IMU's
    // rounding, and the yaw PID's check (fed the logged yaw) judges the yaw column.
    for column in [Column::Roll, Column::Pitch] {
        let against = "Madgwick fed the logged IMU";
        checks.extend(output_check(inputs, column, &stages, &rows, against, inputs.expected.attitude_deg));
    }
    for (column, input) in [(Column::PitchRls, Column::Pitch), (Column::RollRls, Column::Roll)] {
        let check = match checks.iter().find(|c| c.column == input && c.is_mismatch()) {
            Some(bad) => inputs.recorded(column).map(|recorded| {
                let why = format!("its input {} disagrees", bad.column.name());
                Check::not_checked(column, recorded, inputs.expected.rls_deg, why)
            }),
            None => {
                let against = "RLS fed the logged attitude";
                output_check(inputs, column, &stages, &rows, against, inputs.expected.rls_deg)
            }
        };
        checks.extend(check);
    }
    for channel in [PidChannel::Pitch, PidChannel::Yaw] {
        checks.extend(pid_checks(inputs, stack, channel, &rows, &checks));
    }
    let offsets_trusted = checks.iter().all(|c| kind(c.column) != Some(Kind::Offset) || c.verdict == Verdict::Agrees);
    // The pulses replayed with the servo centers and trims the CPG fit found.
    let pulses = inputs.cpg.filter(|_| offsets_trusted).map(|fit| {
        let mut fitted = *stack;
        (fitted.servos.left.center_us, fitted.servos.left.trim_deg) = (fit.center_us[0], fit.trim_deg[0]);
        (fitted.servos.right.center_us, fitted.servos.right.trim_deg) = (fit.center_us[1], fit.trim_deg[1]);
        replay_stages(log, &fitted)
    });
    let flapping = flapping_rows(log, &rows);
    for column in [Column::PwmLeft, Column::PwmRight] {
        let Some(recorded) = inputs.recorded(column) else { continue };
        let why = match (&pulses, inputs.cpg) {
            (Some(pulses), _) => {
                let against = "offset CPG fitted to the pulses, fed the logged offsets";
                checks.extend(output_check(inputs, column, pulses, &flapping, against, inputs.expected.pulse_us));
                continue;
            }
            (None, None) => "no offset CPG in this experiment: nothing replays the pulses",
            (None, Some(_)) => "an offset column it is fed does not agree",
        };
        checks.push(Check::not_checked(column, recorded, inputs.expected.pulse_us, why.to_owned()));
    }
    Validation { checks }
}

/// The agreement of two series over the rows where both have a value.
fn agree(replayed: &[f32], logged: &[f32], rows: &[usize]) -> Option<Agreement> {
    let rows = rows.iter().copied().filter(|&k| replayed[k].is_finite() && logged[k].is_finite());
    agreement(replayed, logged, rows, |a, b| a - b)
}

/// The best of `candidates` within `expected`, by RMSE.
fn best(candidates: impl Iterator<Item = Match>, expected: f64) -> Option<Match> {
    candidates.filter(|m| m.agreement.rmse <= expected).min_by(|a, b| a.agreement.rmse.total_cmp(&b.agreement.rmse))
}

/// A column a block computes (RLS, pulses) against that block's stage replay in `replayed`.
fn output_check(
    inputs: &Inputs,
    column: Column,
    replayed: &FlightLog,
    rows: &[usize],
    against: &str,
    expected: f64,
) -> Option<Check> {
    let recorded = inputs.recorded(column)?;
    let (logged, ours) = (inputs.log.get(column)?, replayed.get(column)?);
    let agreement = agree(ours, logged, rows);
    let verdict = match &agreement {
        None => Verdict::NotChecked("no rows to compare".to_owned()),
        Some(a) if a.rmse <= expected => Verdict::Agrees,
        Some(_) => {
            // The recorded column may hold another replayed quantity (said first: it is
            // what the column holds), or the replayed one may be in another column.
            let other_recorded = inputs.alternatives(column).filter_map(|other| {
                let agreement = agree(ours, &other.values, rows)?;
                Some(Match { what: format!("the replayed {} agrees with {}", column.name(), other.column), agreement })
            });
            let other_replayed =
                Column::ALL.iter().filter(|&&c| c != column && kind(c) == kind(column)).filter_map(|&c| {
                    let agreement = agree(replayed.get(c)?, logged, rows)?;
                    Some(Match { what: format!("{recorded} agrees with the replayed {}", c.name()), agreement })
                });
            Verdict::Mismatch { instead: best(other_replayed, expected).or_else(|| best(other_recorded, expected)) }
        }
    };
    Some(Check {
        column,
        recorded: recorded.to_owned(),
        against: against.to_owned(),
        agreement,
        expected_rmse: expected,
        verdict,
    })
}

/// One PID channel: the offset the PID computes from the logged reference (and RLS pitch or
/// yaw) against the logged offset. On a mismatch every pair of (reference, offset) the
/// mapping knows is tried; the best pair within the expected error tells which of the two
/// columns is the wrong one.
fn pid_checks(
    inputs: &Inputs,
    stack: &StackConfig,
    channel: PidChannel,
    rows: &[usize],
    earlier: &[Check],
) -> Vec<Check> {
    let (reference, offset, measured) = match channel {
        PidChannel::Pitch => (Column::RefPitch, Column::OffsetPitch, Column::PitchRls),
        PidChannel::Yaw => (Column::RefYaw, Column::OffsetYaw, Column::Yaw),
    };
    let expected = inputs.expected.offset_deg;
    let (recorded_reference, recorded_offset) = (inputs.recorded(reference), inputs.recorded(offset));
    let check = |column: Column, recorded: &str, against: String, agreement: Option<Agreement>, verdict: Verdict| {
        Check { column, recorded: recorded.to_owned(), against, agreement, expected_rmse: expected, verdict }
    };
    let not_checked = |why: String| -> Vec<Check> {
        [(reference, recorded_reference), (offset, recorded_offset)]
            .into_iter()
            .filter_map(|(column, recorded)| Some(Check::not_checked(column, recorded?, expected, why.clone())))
            .collect()
    };
    let (Some(recorded_reference), Some(recorded_offset)) = (recorded_reference, recorded_offset) else {
        return not_checked(format!(
            "the {} needs both {} and {} mapped",
            channel.name(),
            reference.name(),
            offset.name()
        ));
    };
    if let Some(input) = earlier.iter().find(|c| c.column == measured && c.is_mismatch()) {
        return not_checked(format!("its input {} disagrees", input.column.name()));
    }
    let log = inputs.log;
    // Candidates: the mapped column first, then the other recorded columns of its kind.
    let references: Vec<(&str, &[f32])> = std::iter::once((recorded_reference, log.get(reference).expect("mapped")))
        .chain(inputs.alternatives(reference).map(|r| (r.column.as_str(), r.values.as_slice())))
        .collect();
    let offsets: Vec<(&str, &[f32])> = std::iter::once((recorded_offset, log.get(offset).expect("mapped")))
        .chain(inputs.alternatives(offset).map(|r| (r.column.as_str(), r.values.as_slice())))
        .collect();
    // The PID's stage runs when its measured input is in the log (or, for the pitch RLS,
    // replayed from the logged attitude).
    let computed_from = |values: &[f32]| -> Option<Vec<f32>> {
        let mut fed = log.clone();
        fed.set(reference, values.to_vec());
        replay_stages(&fed, stack).remove(offset)
    };
    let pid = channel.name();
    let source = if inputs.recorded(measured).is_some() { "logged" } else { "replayed" };
    let against_offset = |r: usize| format!("{pid} fed {} and the {source} {}", references[r].0, measured.name());
    let against_reference = |o: usize| format!("{pid}'s offset from it vs {}", offsets[o].0);
    let Some(computed) = computed_from(references[0].1) else {
        return not_checked(format!("the {pid} needs its input {} mapped", measured.name()));
    };
    let Some(mapped) = agree(&computed, offsets[0].1, rows) else {
        return not_checked("no rows to compare".to_owned());
    };
    if mapped.rmse <= expected {
        return vec![
            check(reference, recorded_reference, against_reference(0), Some(mapped.clone()), Verdict::Agrees),
            check(offset, recorded_offset, against_offset(0), Some(mapped), Verdict::Agrees),
        ];
    }
    let mut pairs: Vec<(usize, usize, Agreement)> = Vec::new();
    for (r, (_, values)) in references.iter().enumerate() {
        let computed = computed_from(values).expect("the stage ran for the mapped reference");
        for (o, (_, logged)) in offsets.iter().enumerate() {
            pairs.extend(agree(&computed, logged, rows).map(|a| (r, o, a)));
        }
    }
    let fitting =
        pairs.iter().filter(|(_, _, a)| a.rmse <= expected).min_by(|a, b| a.2.rmse.total_cmp(&b.2.rmse)).cloned();
    let Some((r, o, a)) = fitting else {
        let none = || Verdict::Mismatch { instead: None };
        return vec![
            check(reference, recorded_reference, against_reference(0), Some(mapped.clone()), none()),
            check(offset, recorded_offset, against_offset(0), Some(mapped), none()),
        ];
    };
    let reference_check = if r == 0 {
        check(reference, recorded_reference, against_reference(o), Some(a.clone()), Verdict::Agrees)
    } else {
        let what =
            format!("the {} the {pid} computes from {} agrees with {}", offset.name(), references[r].0, offsets[o].0);
        let instead = Some(Match { what, agreement: a.clone() });
        check(reference, recorded_reference, against_reference(0), Some(mapped.clone()), Verdict::Mismatch { instead })
    };
    let offset_check = if o == 0 {
        check(offset, recorded_offset, against_offset(r), Some(a), Verdict::Agrees)
    } else {
        let what = format!("the replayed {} agrees with {}", offset.name(), offsets[o].0);
        let instead = Some(Match { what, agreement: a });
        check(offset, recorded_offset, against_offset(0), Some(mapped), Verdict::Mismatch { instead })
    };
    vec![reference_check, offset_check]
}
