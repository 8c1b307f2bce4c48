//! The importer does not trust a log's column names: synthetic AirPulse-format logs flown by
//! the baseline stack validate with the right mapping, and with two columns swapped the
//! import fails naming the column and what it agrees with instead.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::synthetic::{Tracking, fly, set_column, swap_columns, write_recorded};
use datagen::Result;
use datagen::config;
use datagen::import::{GainSource, ImportOptions, ImportReport, import, import_with};
use datagen::log::{Column, FlightLog};
use datagen::mapping::{Mapping, PidChannel, PidGains};
use datagen::validation::Verdict;
use snn_infer::stack::StackConfig;

fn stack() -> StackConfig {
    config::load(&common::config("stack.toml"), &[]).unwrap()
}

/// A synthetic log of `tracking`, flown with `stack`, edited by `edit`, written as `name`.
fn recorded(
    dir: &Path,
    name: &str,
    stack: &StackConfig,
    tracking: Tracking,
    edit: impl Fn(String) -> String,
) -> PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, edit(write_recorded(stack, &fly(stack, tracking)))).unwrap();
    path
}

fn import_log(path: &Path, experiment: Option<&str>, accept_mismatch: bool) -> Result<(FlightLog, ImportReport)> {
    let mapping_path = common::config("airpulse.toml");
    let mapping = Mapping::load(&mapping_path).unwrap();
    import_with(path, &mapping_path, &mapping, &stack(), ImportOptions { experiment, accept_mismatch })
}

/// The verdict of one canonical column.
fn verdict(report: &ImportReport, column: Column) -> &Verdict {
    &report
        .validation
        .checks
        .iter()
        .find(|c| c.column == column)
        .unwrap_or_else(|| panic!("{column:?} not checked"))
        .verdict
}

fn message(result: Result<(FlightLog, ImportReport)>) -> String {
    result.expect_err("the import must fail").to_string()
}

#[test]
fn correct_mapping_validates_every_onboard_column() {
    let dir = common::scratch("validation-correct");
    let stack = stack();
    for (tracking, name, experiment, checked) in [
        (
            Tracking::Pitch,
            "A_offset_0.6_0.55_0.05_trial1.csv",
            "pitch_offset",
            &[
                Column::Roll,
                Column::Pitch,
                Column::PitchRls,
                Column::RollRls,
                Column::RefPitch,
                Column::OffsetPitch,
                Column::PwmLeft,
                Column::PwmRight,
            ][..],
        ),
        (
            Tracking::Yaw,
            "A_offset_0.15_0.0_0.0_trial1.csv",
            "yaw_offset",
            &[Column::Roll, Column::Pitch, Column::RefYaw, Column::OffsetYaw, Column::PwmLeft, Column::PwmRight][..],
        ),
    ] {
        let path = recorded(&dir, name, &stack, tracking, |csv| csv);
        let (_, report) = import_log(&path, None, false).unwrap();
        assert_eq!(report.experiment, experiment);
        let columns: Vec<Column> = report.validation.checks.iter().map(|c| c.column).collect();
        assert_eq!(columns, checked);
        for check in &report.validation.checks {
            assert_eq!(check.verdict, Verdict::Agrees, "{check}");
            // The logged values are the stack's, rounded to 0.01; the lost samples cost the
            // RLS a transient (0.26° RMSE on pitch).
            let rmse = check.agreement.as_ref().unwrap().rmse;
            assert!(rmse < 0.2 * check.expected_rmse, "{check}");
        }
        assert!(report.rejected.is_empty());
        let gains = report.gains.unwrap();
        assert_eq!(gains.source, GainSource::FileName);
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn swapped_rls_columns_are_named_with_what_they_agree_with() {
    let dir = common::scratch("validation-rls");
    let stack = stack();
    let path = recorded(&dir, "A_offset_0.6_0.55_0.05_trial1.csv", &stack, Tracking::Pitch, |csv| {
        swap_columns(&csv, "LRS_pitch", "LRS_roll")
    });
    let e = message(import_log(&path, None, false));
    assert!(e.starts_with(&format!("{}: pitch_offset experiment: ", path.display())), "{e}");
    assert!(e.contains("column `LRS_pitch` (pitch_rls_deg): RMSE"), "{e}");
    assert!(e.contains("instead LRS_pitch agrees with the replayed roll_rls_deg"), "{e}");
    assert!(e.contains("instead LRS_roll agrees with the replayed pitch_rls_deg"), "{e}");
    assert!(e.contains("column `LRS_roll` (roll_rls_deg): RMSE"), "{e}");
    assert!(e.ends_with("--accept-mismatch imports it anyway"), "{e}");
    assert_eq!(e.lines().count(), 1);

    // Accepted: the log comes back with the mismatches listed, and the PID fed the wrong
    // RLS is not judged.
    let (log, report) = import_log(&path, None, true).unwrap();
    assert!(log.len() > 500);
    let mismatched: Vec<Column> = report.validation.mismatches().map(|c| c.column).collect();
    assert_eq!(mismatched, [Column::PitchRls, Column::RollRls]);
    let Verdict::Mismatch { instead: Some(instead) } = verdict(&report, Column::PitchRls) else { panic!() };
    assert!(instead.agreement.rmse < 0.1, "{instead:?}");
    assert!(matches!(verdict(&report, Column::OffsetPitch), Verdict::NotChecked(why) if why.contains("pitch_rls_deg")));
    assert!(matches!(verdict(&report, Column::PwmLeft), Verdict::NotChecked(_)));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn swapped_attitude_columns_are_refused_and_the_rls_fed_them_is_not_judged() {
    let dir = common::scratch("validation-attitude");
    let stack = stack();
    let path = recorded(&dir, "A_offset_0.6_0.55_0.05_trial1.csv", &stack, Tracking::Pitch, |csv| {
        swap_columns(&csv, "roll_6", "pitch_6")
    });
    let e = message(import_log(&path, None, false));
    assert!(e.contains("column `pitch_6` (roll_deg): RMSE"), "{e}");
    assert!(e.contains("column `roll_6` (pitch_deg): RMSE"), "{e}");
    assert!(e.contains("(Madgwick fed the logged IMU"), "{e}");
    assert_eq!(e.lines().count(), 1);
    // Accepted: the RLS fed the swapped attitude is not judged; the PID, fed the logged RLS
    // columns (not swapped), still is.
    let (_, report) = import_log(&path, None, true).unwrap();
    let mismatched: Vec<Column> = report.validation.mismatches().map(|c| c.column).collect();
    assert!(mismatched.starts_with(&[Column::Roll, Column::Pitch]), "{mismatched:?}");
    assert!(matches!(verdict(&report, Column::PitchRls), Verdict::NotChecked(why) if why.contains("pitch_deg")));
    assert!(matches!(verdict(&report, Column::RollRls), Verdict::NotChecked(why) if why.contains("roll_deg")));
    assert_eq!(verdict(&report, Column::OffsetPitch), &Verdict::Agrees);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn swapped_references_are_found_through_the_offsets() {
    let dir = common::scratch("validation-references");
    let stack = stack();
    // Pitch experiment: `Target_pitch` now holds the (zero) yaw reference.
    let path = recorded(&dir, "A_offset_0.6_0.55_0.05_trial1.csv", &stack, Tracking::Pitch, |csv| {
        swap_columns(&csv, "Target_pitch", "Target_roll")
    });
    let e = message(import_log(&path, None, false));
    assert!(e.contains("column `Target_pitch` (ref_pitch_deg)"), "{e}");
    assert!(
        e.contains("instead the offset_pitch_deg the pitch_pid computes from Target_roll agrees with Pitch_offset"),
        "{e}"
    );
    // The offset column is right: the PID fed the other reference reproduces it.
    assert!(!e.contains("column `Pitch_offset`"), "{e}");
    let (_, report) = import_log(&path, None, true).unwrap();
    assert_eq!(verdict(&report, Column::OffsetPitch), &Verdict::Agrees);

    // Yaw experiment: `Target_roll` now holds the constant pitch setpoint.
    let path = recorded(&dir, "A_offset_0.15_0.0_0.0_trial1.csv", &stack, Tracking::Yaw, |csv| {
        swap_columns(&csv, "Target_pitch", "Target_roll")
    });
    let e = message(import_log(&path, None, false));
    assert!(e.contains("yaw_offset experiment: column `Target_roll` (ref_yaw_deg)"), "{e}");
    assert!(e.contains("the offset_yaw_deg the yaw_pid computes from Target_pitch agrees with Roll_offset"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn swapped_offsets_are_named_with_the_column_that_holds_the_replayed_offset() {
    let dir = common::scratch("validation-offsets");
    let stack = stack();
    let path = recorded(&dir, "A_offset_0.6_0.55_0.05_trial1.csv", &stack, Tracking::Pitch, |csv| {
        swap_columns(&csv, "Pitch_offset", "Roll_offset")
    });
    // `Pitch_offset` is now all zeros: the yaw experiment is the only candidate, and
    // nothing reproduces its columns.
    let e = message(import_log(&path, None, false));
    assert!(e.contains("yaw_offset experiment: column `Target_roll` (ref_yaw_deg)"), "{e}");
    // Named, the pitch experiment finds the pitch offset in `Roll_offset`.
    let e = message(import_log(&path, Some("pitch_offset"), false));
    assert!(e.contains("column `Pitch_offset` (offset_pitch_deg)"), "{e}");
    assert!(e.contains("instead the replayed offset_pitch_deg agrees with Roll_offset"), "{e}");
    assert!(!e.contains("column `Target_pitch`"), "the reference is right: {e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn of_several_candidate_experiments_the_one_that_agrees_is_kept() {
    let dir = common::scratch("validation-choice");
    let stack = stack();
    // A pitch log whose `Roll_offset` carries something non-zero that no yaw PID computed:
    // the yaw experiment is a candidate too, and is rejected by its agreement.
    let path = recorded(&dir, "A_offset_0.6_0.55_0.05_trial1.csv", &stack, Tracking::Pitch, |csv| {
        set_column(&csv, "Roll_offset", |row| (row % 7) as f32)
    });
    let (_, report) = import_log(&path, None, false).unwrap();
    assert_eq!(report.experiment, "pitch_offset");
    assert!(report.validation.fits());
    let rejected: Vec<&str> = report.rejected.iter().map(|(name, _)| name.as_str()).collect();
    assert_eq!(rejected, ["yaw_offset"]);
    assert!(!report.rejected[0].1.fits());

    // `Pitch_p` non-zero as well: the stroke-velocity experiment (no offset CPG, so its
    // pulses are not compared) fits as well as the pitch one — refused, both listed.
    let path = recorded(&dir, "A_offset_0.6_0.55_0.05_trial2.csv", &stack, Tracking::Pitch, |csv| {
        set_column(&csv, "Pitch_p", |_| 2.0)
    });
    let e = message(import_log(&path, None, false));
    assert!(e.contains("several experiments of the mapping agree with the replay"), "{e}");
    assert!(e.contains("stroke_velocity: 6 columns agree | pitch_offset: 8 columns agree"), "{e}");
    assert!(e.ends_with("name one with --experiment"), "{e}");
    let (_, report) = import_log(&path, Some("stroke_velocity"), false).unwrap();
    assert_eq!(report.experiment, "stroke_velocity");

    // Both candidates wrong: refused, each listed with its mismatch.
    let path = recorded(&dir, "A_offset_0.6_0.55_0.05_trial3.csv", &stack, Tracking::Pitch, |csv| {
        set_column(&swap_columns(&csv, "LRS_pitch", "LRS_roll"), "Roll_offset", |row| (row % 7) as f32)
    });
    let e = message(import_log(&path, None, false));
    assert!(e.contains("no experiment of the mapping agrees with the replay (yaw_offset: column"), "{e}");
    assert!(e.contains("| pitch_offset: column `LRS_pitch` (pitch_rls_deg)"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn pid_gains_come_from_the_file_name() {
    let dir = common::scratch("validation-gains");
    let base = stack();
    let gains = PidGains { kp: 0.9, ki: 0.3, kd: 0.02 };
    let flown = PidChannel::Pitch.with_gains(&base, gains);
    let path = recorded(&dir, "A_offset_0.9_0.3_0.02_trial4.csv", &flown, Tracking::Pitch, |csv| csv);
    let (_, report) = import_log(&path, None, false).unwrap();
    let used = report.gains.unwrap();
    assert_eq!((used.pid, used.gains, used.source), (PidChannel::Pitch, gains, GainSource::FileName));
    assert!(report.validation.fits(), "{}", report.validation.summary());

    // The same flight under a name with the stack's gains: its offsets disagree.
    let renamed = dir.join("A_offset_0.6_0.55_0.05_trial4.csv");
    std::fs::copy(&path, &renamed).unwrap();
    let e = message(import_log(&renamed, None, false));
    assert!(e.contains("column `Pitch_offset` (offset_pitch_deg): RMSE"), "{e}");

    // A name the pattern does not match.
    let unnamed = dir.join("flight.csv");
    std::fs::copy(&path, &unnamed).unwrap();
    let e = message(import_log(&unnamed, None, false));
    assert!(
        e.starts_with(&format!(
            "{}: file name does not match the pattern \"A_{{experiment}}_{{kp}}_{{ki}}_{{kd}}_trial{{trial}}.csv\"",
            unnamed.display()
        )),
        "{e}"
    );

    // Gains stated in the mapping win over the stack, and must not contradict the name.
    let mapping_text = std::fs::read_to_string(common::config("airpulse.toml")).unwrap();
    let with_gains = mapping_text
        .replace("name = \"pitch_offset\"\n", "name = \"pitch_offset\"\ngains = { kp = 0.9, ki = 0.3, kd = 0.02 }\n");
    let mapping_path = dir.join("gains.toml");
    std::fs::write(&mapping_path, with_gains.replace("file_name = ", "# file_name = ")).unwrap();
    let mapping = Mapping::load(&mapping_path).unwrap();
    let (_, report) = import(&unnamed, &mapping_path, &mapping, &base, None).unwrap();
    assert_eq!(report.gains.unwrap().source, GainSource::Mapping);
    std::fs::write(&mapping_path, &with_gains).unwrap();
    let mapping = Mapping::load(&mapping_path).unwrap();
    let e = message(import(&renamed, &mapping_path, &mapping, &base, None));
    assert!(
        e.contains("the file name gives pitch_pid kp 0.6 ki 0.55 kd 0.05, but key `experiments.pitch_offset.gains`"),
        "{e}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn cli_refuses_a_contradicting_log_in_one_line_and_writes_nothing() {
    let dir = common::scratch("validation-cli");
    let stack = stack();
    let path = recorded(&dir, "A_offset_0.6_0.55_0.05_trial1.csv", &stack, Tracking::Pitch, |csv| {
        swap_columns(&csv, "LRS_pitch", "LRS_roll")
    });
    let out = dir.join("out.csv");
    let run = |extra: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_datagen"))
            .current_dir(common::repo())
            .arg("import")
            .arg(&path)
            .arg("--out")
            .arg(&out)
            .args(extra)
            .output()
            .unwrap()
    };
    let refused = run(&[]);
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert_eq!(refused.status.code(), Some(1), "{stderr}");
    assert_eq!(stderr.trim_end().lines().count(), 1, "{stderr}");
    assert!(
        stderr.starts_with(&format!("error: {}: pitch_offset experiment: column `LRS_pitch`", path.display())),
        "{stderr}"
    );
    assert!(!out.exists());
    assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 1, "only the recorded log");

    let accepted = run(&["--accept-mismatch"]);
    let stdout = String::from_utf8_lossy(&accepted.stdout);
    assert!(accepted.status.success(), "{}", String::from_utf8_lossy(&accepted.stderr));
    assert!(stdout.contains("warning: column `LRS_pitch` (pitch_rls_deg)"), "{stdout}");
    assert!(stdout.contains("MISMATCH"), "{stdout}");
    assert!(FlightLog::read(&out).unwrap().len() > 500);
    std::fs::remove_dir_all(&dir).unwrap();
}
