//! Every kind of bad input gets a one-line error that names the file (and the line and
//! column or key), a non-zero exit, no panic, and no output file.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

const GOOD_LOG: &str = "t_s,gap_steps,gyro_x_dps,gyro_y_dps,gyro_z_dps,acc_x_g,acc_y_g,acc_z_g\n\
0,0,0,0,0,0,0,1\n0.01,0,1,2,3,0,0,1\n0.02,0,1,2,3,0,0,1\n";

struct Failure {
    stderr: String,
}

/// Runs `datagen`, expecting failure; checks the common rules and returns stderr.
fn fails(args: &[&str], out: &Path) -> Failure {
    let output = Command::new(env!("CARGO_BIN_EXE_datagen")).current_dir(common::repo()).args(args).output().unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr).into_owned();
    assert!(
        !output.status.success(),
        "expected failure for {args:?}; stdout: {}",
        String::from_utf8_lossy(&output.stdout)
    );
    assert_eq!(output.status.code(), Some(1), "{args:?}: {stderr}");
    assert!(!stderr.contains("panicked"), "{args:?} panicked: {stderr}");
    assert_eq!(stderr.trim_end().lines().count(), 1, "{args:?}: not one line: {stderr}");
    assert!(stderr.starts_with("error: "), "{stderr}");
    assert!(!out.exists(), "{args:?} left an output file");
    let dir = out.parent().unwrap();
    let leftovers: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.to_string_lossy().contains(".tmp-"))
        .collect();
    assert!(leftovers.is_empty(), "temporary files left: {leftovers:?}");
    Failure { stderr }
}

fn write(dir: &Path, name: &str, contents: &[u8]) -> String {
    let path = dir.join(name);
    std::fs::write(&path, contents).unwrap();
    path.to_string_lossy().into_owned()
}

#[test]
fn canonical_log_errors_name_file_line_and_column() {
    let dir = common::scratch("bad-canonical");
    let out = dir.join("replayed.csv");
    let out_arg = out.to_string_lossy().into_owned();
    let replay = |log: &str| fails(&["replay", log, "--out", &out_arg], &out);

    let missing = dir.join("nope.csv").to_string_lossy().into_owned();
    assert!(replay(&missing).stderr.contains("nope.csv"));

    let empty = write(&dir, "empty.csv", b"");
    assert!(replay(&empty).stderr.contains("empty.csv: empty file"));

    let binary = write(&dir, "binary.csv", &[0xff, 0xfe, 0x00, 0x81, b'\n', 0x90, 0x91]);
    let e = replay(&binary).stderr;
    assert!(e.contains("binary.csv") && e.contains("not CSV"), "{e}");

    let not_csv = write(&dir, "prose.csv", b"Dear robot,\nplease fly.\n");
    let e = replay(&not_csv).stderr;
    assert!(e.contains("prose.csv:1: column `Dear robot`") && e.contains("unknown column"), "{e}");

    let no_gyro = write(&dir, "no_gyro.csv", GOOD_LOG.replace("gyro_z_dps", "gyro_w_dps").as_bytes());
    assert!(replay(&no_gyro).stderr.contains("no_gyro.csv:1: column `gyro_w_dps`: unknown column"));

    let short = GOOD_LOG
        .replace("t_s,gap_steps,gyro_x_dps,", "t_s,gap_steps,")
        .replace("0,0,0,0,0,0,0,1", "0,0,0,0,0,0,1")
        .replace("0.01,0,1,2,3,0,0,1", "0.01,0,2,3,0,0,1")
        .replace("0.02,0,1,2,3,0,0,1", "0.02,0,2,3,0,0,1");
    let missing_column = write(&dir, "missing.csv", short.as_bytes());
    assert!(replay(&missing_column).stderr.contains("missing.csv:1: column `gyro_x_dps`: missing required column"));

    let text = write(&dir, "text.csv", GOOD_LOG.replace("0.01,0,1,2,3", "0.01,0,1,two,3").as_bytes());
    let e = replay(&text).stderr;
    assert!(e.contains("text.csv:3: column `gyro_y_dps`: expected a number, found \"two\""), "{e}");

    let nan = write(&dir, "nan.csv", GOOD_LOG.replace("0.02,0,1,2,3", "0.02,0,1,NaN,3").as_bytes());
    assert!(replay(&nan).stderr.contains("nan.csv:4: column `gyro_y_dps`: expected a finite number"));

    let inf = write(&dir, "inf.csv", GOOD_LOG.replace("0.02,0,1,2,3", "0.02,0,1,2,inf").as_bytes());
    assert!(replay(&inf).stderr.contains("inf.csv:4: column `gyro_z_dps`: expected a finite number"));

    let backwards = write(&dir, "backwards.csv", GOOD_LOG.replace("0.02,0,1", "0.005,0,1").as_bytes());
    assert!(replay(&backwards).stderr.contains("backwards.csv:4: column `t_s`: time goes backwards"));

    let ragged = write(&dir, "ragged.csv", GOOD_LOG.replace("0.01,0,1,2,3,0,0,1", "0.01,0,1,2,3,0,0").as_bytes());
    assert!(replay(&ragged).stderr.contains("ragged.csv:3: expected 8 fields like the header, found 7"));

    // Gaps: whole, ≥ 0 and bounded (a gap of 1e12 samples would overflow the step counts).
    for (gap, name) in
        [("1e12", "gap-huge.csv"), ("360001", "gap-bound.csv"), ("-1", "gap-negative.csv"), ("1.5", "gap-half.csv")]
    {
        let bad_gap = write(&dir, name, GOOD_LOG.replace("0.02,0,1", &format!("0.02,{gap},1")).as_bytes());
        let e = replay(&bad_gap).stderr;
        assert!(
            e.contains(&format!(
                "{name}:4: column `gap_steps`: expected a whole number of missing samples from 0 to 360000"
            )),
            "{e}"
        );
    }
    let longest = write(&dir, "gap-longest.csv", GOOD_LOG.replace("0.02,0,1", "3600.02,360000,1").as_bytes());
    assert!(datagen::log::FlightLog::read(std::path::Path::new(&longest)).is_ok(), "the bound itself is a gap");

    let header_only = write(&dir, "header.csv", GOOD_LOG.lines().next().unwrap().as_bytes());
    assert!(replay(&header_only).stderr.contains("header.csv: no data rows"));
    std::fs::remove_dir_all(&dir).unwrap();
}

const RECORDED: &str = "wx_x,wx_y,wy_x,wy_y,wz_x,wz_y,ax_x,ax_y,ay_x,ay_y,az_x,az_y,roll_6_x,roll_6_y,pitch_6_x,pitch_6_y,yaw_6_x,yaw_6_y,pwm1_x,pwm1_y,pwm2_x,pwm2_y,Pitch_p_x,Pitch_p_y,Roll_offset_x,Roll_offset_y,Pitch_offset_x,Pitch_offset_y,Target_pitch_x,Target_pitch_y,LRS_pitch_x,LRS_pitch_y,LRS_roll_x,LRS_roll_y\n";

fn recorded_row(t: f64, wx: &str) -> String {
    let cells: Vec<String> = (0..17).map(|i| format!("{t},{}", if i == 0 { wx } else { "0" })).collect();
    cells.join(",") + "\n"
}

#[test]
fn recorded_log_and_mapping_errors() {
    let dir = common::scratch("bad-recorded");
    let out = dir.join("canonical.csv");
    let out_arg = out.to_string_lossy().into_owned();
    let import =
        |recorded: &str, mapping: &str| fails(&["import", recorded, "--mapping", mapping, "--out", &out_arg], &out);
    let mapping = common::config("airpulse.toml").to_string_lossy().into_owned();
    let good = |rows: &[(f64, &str)]| {
        rows.iter().fold(format!("{RECORDED}{}", recorded_row(0.0, "0")), |s, (t, wx)| s + &recorded_row(*t, wx))
    };

    let missing = dir.join("absent.csv").to_string_lossy().into_owned();
    assert!(import(&missing, &mapping).stderr.contains("absent.csv"));

    let empty = write(&dir, "empty.csv", b"\n");
    assert!(import(&empty, &mapping).stderr.contains("empty.csv: empty file"));

    let prose = write(&dir, "prose.csv", b"just some words\nand more\n");
    let e = import(&prose, &mapping).stderr;
    assert!(e.contains("prose.csv:1: column `") && e.contains("no such column, but the mapping"), "{e}");

    let text = write(&dir, "text.csv", good(&[(10.0, "1"), (20.0, "fast")]).as_bytes());
    let e = import(&text, &mapping).stderr;
    assert!(e.contains("text.csv:4: column `wx_y`: expected a number, found \"fast\""), "{e}");

    let nan = write(&dir, "nan.csv", good(&[(10.0, "1"), (20.0, "nan")]).as_bytes());
    assert!(import(&nan, &mapping).stderr.contains("nan.csv:4: column `wx_y`: expected a finite number"));

    let inf = write(&dir, "inf.csv", good(&[(10.0, "-inf"), (20.0, "1")]).as_bytes());
    assert!(import(&inf, &mapping).stderr.contains("inf.csv:3: column `wx_y`: expected a finite number"));

    // Timestamps in ms: a jump of 1e12 ms is more samples missing than any gap may hold.
    let jump = write(&dir, "jump.csv", good(&[(10.0, "1"), (20.0, "1"), (1e12, "1")]).as_bytes());
    let e = import(&jump, &mapping).stderr;
    assert!(
        e.contains("jump.csv:5: column `wy_x`: the timestamp jumps") && e.contains("more than 360000 samples missing"),
        "{e}"
    );

    let backwards = write(&dir, "backwards.csv", good(&[(10.0, "1"), (20.0, "1"), (5.0, "1")]).as_bytes());
    let e = import(&backwards, &mapping).stderr;
    assert!(e.contains("backwards.csv:5: column `wy_x`: timestamp goes backwards"), "{e}");

    // A mapping that names a column the log does not have.
    let log = write(&dir, "good.csv", good(&[(10.0, "1"), (20.0, "1")]).as_bytes());
    let text = std::fs::read_to_string(&mapping).unwrap().replace("column = \"wz\"", "column = \"omega_z\"");
    let bad_mapping = write(&dir, "bad_mapping.toml", text.as_bytes());
    let e = import(&log, &bad_mapping).stderr;
    assert!(
        e.contains("good.csv:1: column `omega_z_x`: no such column, but the mapping") && e.contains("bad_mapping.toml"),
        "{e}"
    );

    // Mapping keys: an unknown canonical column, a bad sign, a unit of the wrong kind.
    let base = std::fs::read_to_string(&mapping).unwrap();
    for (from, to, expect) in [
        ("yaw_deg = {", "yaw_angle = {", "key `signals.yaw_angle`: not a canonical flight-log column"),
        ("column = \"ay\", sign = -1", "column = \"ay\", sign = -2", "key `signals.acc_x_g.sign`: expected 1 or -1"),
        ("column = \"az\", unit = \"g\"", "column = \"az\", unit = \"deg\"", "key `signals.acc_z_g.unit`"),
        ("skip_rows = 1", "skip_rows = 1\nspeed = 3", "bad_key.toml:"),
        ("offset_deg = 1.0", "offset_deg = 0.0", "key `expected_rmse.offset_deg`: must be finite and > 0"),
        ("_{kd}_trial", "_trial", "key `file_name`: expected one `{kd}` field"),
        (
            "format = \"paired_timestamps\"",
            "format = \"paired_timestamps\"\ntimestamp_column = \"t\"",
            "key `timestamp_column`: only format = \"single_timestamp\" has a timestamp column",
        ),
        (
            "format = \"paired_timestamps\"",
            "format = \"single_timestamp\"",
            "key `timestamp_column`: format = \"single_timestamp\" needs the name",
        ),
        (
            "name = \"yaw_offset\"\n",
            "name = \"yaw_offset\"\ngains = { kp = -1, ki = 0, kd = 0 }\n",
            "key `experiments.yaw_offset.gains.kp`: must be finite and ≥ 0",
        ),
    ] {
        let broken = write(&dir, "bad_key.toml", base.replacen(from, to, 1).as_bytes());
        let e = import(&log, &broken).stderr;
        assert!(e.contains(expect), "{from} → {to}: {e}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn stack_config_errors_name_the_key() {
    let dir = common::scratch("bad-stack");
    let log = write(&dir, "log.csv", GOOD_LOG.as_bytes());
    let out = dir.join("replayed.csv");
    let out_arg = out.to_string_lossy().into_owned();
    let base = std::fs::read_to_string(common::config("stack.toml")).unwrap();
    for (from, to, expect) in [
        ("beta = 0.8", "beta = 0.8\ngain = 2", "unknown field `gain`"),
        ("frequency_hz = 3.25", "frequency_hz = 0.0", "key `cpg.frequency_hz`: must be finite and > 0"),
        ("forgetting = 0.97", "forgetting = 1.5", "key `rls.forgetting`: must be in (0, 1]"),
        ("mounting = [\"-y\", \"+x\", \"+z\"]", "mounting = [\"+y\", \"+x\", \"+z\"]", "mirror image"),
        ("kp = 0.6", "kp = \"high\"", "stack.toml:"),
    ] {
        let stack = write(&dir, "stack.toml", base.replacen(from, to, 1).as_bytes());
        let e = fails(&["replay", &log, "--stack", &stack, "--out", &out_arg], &out).stderr;
        assert!(e.contains(expect), "{from} → {to}: {e}");
    }
    let stack = common::config("stack.toml").to_string_lossy().into_owned();
    let e = fails(&["replay", &log, "--stack", &stack, "--set", "pid.kp=1", "--out", &out_arg], &out).stderr;
    assert!(e.contains("unknown field `pid`"), "{e}");
    let e = fails(&["replay", &log, "--stack", &stack, "--set", "sample_rate_hz.x=1", "--out", &out_arg], &out).stderr;
    assert!(e.contains("key `sample_rate_hz.x`: `sample_rate_hz` is a value, not a table"), "{e}");
    let e = fails(&["replay", &log, "--stack", &stack, "--set", "madgwick.beta=-1", "--out", &out_arg], &out).stderr;
    assert!(e.contains("key `madgwick.beta`: must be finite and ≥ 0"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn logs_that_contradict_the_replay_are_refused() {
    use common::synthetic::{Tracking, fly, set_column, swap_columns, write_recorded};

    let dir = common::scratch("bad-contradicting");
    let out = dir.join("canonical.csv");
    let out_arg = out.to_string_lossy().into_owned();
    let stack: snn_infer::stack::StackConfig = datagen::config::load(&common::config("stack.toml"), &[]).unwrap();
    let csv = write_recorded(&stack, &fly(&stack, Tracking::Pitch));
    let name = "A_offset_0.6_0.55_0.05_trial1.csv";
    for (edit, expect) in [
        (swap_columns(&csv, "LRS_pitch", "LRS_roll"), "column `LRS_pitch` (pitch_rls_deg): RMSE"),
        (swap_columns(&csv, "Target_pitch", "Target_roll"), "computes from Target_roll agrees with Pitch_offset"),
        (set_column(&csv, "Pitch_p", |_| 2.0), "several experiments of the mapping agree with the replay"),
    ] {
        let log = write(&dir, name, edit.as_bytes());
        let e = fails(&["import", &log, "--out", &out_arg], &out).stderr;
        assert!(e.starts_with(&format!("error: {log}: ")) && e.contains(expect), "{e}");
    }
    let unnamed = write(&dir, "flight.csv", csv.as_bytes());
    let e = fails(&["import", &unnamed, "--out", &out_arg], &out).stderr;
    assert!(
        e.contains(
            "flight.csv: file name does not match the pattern \"A_{experiment}_{kp}_{ki}_{kd}_trial{trial}.csv\""
        ),
        "{e}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn residual_injection_errors_are_one_line_and_write_nothing() {
    let dir = common::scratch("bad-residual");
    let out = dir.join("data");
    let out_arg = out.to_string_lossy().into_owned();
    let residual = common::config("datagen-residual.toml").to_string_lossy().into_owned();
    let default = common::config("datagen.toml").to_string_lossy().into_owned();
    // On, without logs to cut residuals from.
    let e = fails(&["generate", "--config", &residual, "--out", &out_arg], &out).stderr;
    assert!(e.contains("datagen-residual.toml") && e.contains("key `residual.scale`"), "{e}");
    // Logs given while residuals are off.
    let log = write(&dir, "log.csv", GOOD_LOG.as_bytes());
    let e = fails(&["generate", "--config", &default, "--residuals", &log, "--out", &out_arg], &out).stderr;
    assert!(e.contains("key `residual.scale`: must be > 0 for --residuals"), "{e}");
    // A bad value, named by its key.
    let e =
        fails(&["generate", "--config", &residual, "--set", "residual.segment_s=-2", "--out", &out_arg], &out).stderr;
    assert!(e.contains("key `residual.segment_s`: must be finite and > 0"), "{e}");
    // A folder without recorded logs.
    let empty = dir.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let e =
        fails(&["generate", "--config", &residual, "--residuals", &empty.to_string_lossy(), "--out", &out_arg], &out)
            .stderr;
    assert!(e.contains("empty: holds no recorded logs"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn augmentation_configs_are_checked_naming_the_file_and_key() {
    let dir = common::scratch("bad-augment");
    let path = dir.join("augment.toml");
    std::fs::write(&path, "variants = 2\nseed = 1\ntilt_max_deg = 95.0\n").unwrap();
    let error = datagen::augment::load(&path).unwrap_err().to_string();
    assert!(error.contains("augment.toml") && error.contains("tilt_max_deg = 95"), "{error}");
    std::fs::write(&path, "variants = 2\nseed = 1\ntilt_deg = 5.0\n").unwrap();
    let error = datagen::augment::load(&path).unwrap_err().to_string();
    assert!(error.contains("augment.toml") && error.contains("tilt_deg"), "{error}");
    std::fs::write(&path, "variants = 2\nseed = 1\ntilt_max_deg = 5.0\nfrequency_hz = [2.0, 4.5]\n").unwrap();
    assert_eq!(datagen::augment::load(&path).unwrap().frequency_hz, Some([2.0, 4.5]));
}
