//! `datagen calibrate` on the real logs: the held-out split, the spectral rows, and the
//! simulator's spikiness (the real logs' high-passed signals are heavy-tailed).

mod common;

use std::process::Command;

fn calibrate(real: &std::path::Path, extra: &[&str]) -> std::process::Output {
    calibrate_config(&common::config("datagen.toml"), real, extra)
}

fn calibrate_config(config: &std::path::Path, real: &std::path::Path, extra: &[&str]) -> std::process::Output {
    let mut args = vec!["calibrate", "--config", config.to_str().unwrap(), "--real", real.to_str().unwrap()];
    args.extend_from_slice(&["--flights", "2"]);
    args.extend_from_slice(extra);
    Command::new(env!("CARGO_BIN_EXE_datagen")).current_dir(common::repo()).args(&args).output().unwrap()
}

/// The sim/held-out ratio cell of a table row.
fn held_out_ratio(table: &str, statistic: &str) -> f64 {
    let row = table.lines().find(|l| l.starts_with(&format!("| {statistic} |"))).expect("row present");
    let cells: Vec<&str> = row.trim_matches('|').split('|').map(str::trim).collect();
    cells[cells.len() - 1].split(' ').next().unwrap().parse().unwrap()
}

#[test]
fn calibrate_holds_logs_out_and_reports_spectral_statistics() {
    let Some(real) = common::airpulse_dir("calibrate_holds_logs_out_and_reports_spectral_statistics") else {
        return;
    };
    let on = ["--calibrate-on", "A_offset_0.6_0.55_0.05_trial2", "A_strokvel_0.6_0.7_0.07_trial2.csv"];
    let output = calibrate(&real, &on);
    let table = String::from_utf8_lossy(&output.stdout);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let header = table.lines().next().unwrap();
    assert!(header.contains("A_offset_0.15_0.0_0.0_trial5 (held out)"), "{header}");
    assert!(header.contains("A_offset_0.6_0.55_0.05_trial2 (calibration)"), "{header}");
    assert!(header.contains("A_strokvel_0.6_0.7_0.07_trial2 (calibration)"), "{header}");
    for statistic in [
        "gyro y power, harmonic 1, (deg/s)²",
        "acc x power, above harmonic 5, g²",
        "pitch-rate beat period variation (std/mean)",
        "coherence gyro y – acc x at the fundamental",
        "acc y high-passed excess kurtosis",
        "gyro z high-passed fraction beyond 4σ",
    ] {
        assert!(table.contains(&format!("| {statistic} |")), "{statistic} missing");
    }
    assert!(table.contains("within 20% of the held-out logs:"));
    // Whether the real logs agree among themselves (each within 20% of their mean): the
    // wingbeat frequency does (3.46 / 3.26 / 3.27 Hz), the pitch rate's 2nd harmonic does not
    // (31757 on the calibration logs pooled, 11873 on the held-out one).
    let column = header.split('|').map(str::trim).position(|c| c.starts_with("logs agree")).expect("agree column");
    let agree = |statistic: &str| {
        let row = table.lines().find(|l| l.starts_with(&format!("| {statistic} |"))).expect("row present");
        row.split('|').map(str::trim).nth(column).unwrap().to_owned()
    };
    assert_eq!(agree("pitch undulation frequency, Hz"), "✓");
    assert_eq!(agree("gyro y power, harmonic 2, (deg/s)²"), "✗");
    assert!(table.contains("on which the logs agree"));
    // The robot's fundamental and its pitch-rate coherence hold on the held-out log, and the
    // simulated accelerometer is heavy-tailed like the robot's, not Gaussian.
    for statistic in ["gyro y power, harmonic 1, (deg/s)²", "coherence gyro y – acc x at the fundamental"] {
        let q = held_out_ratio(&table, statistic);
        assert!((q - 1.0).abs() <= 0.3, "{statistic}: sim / held-out {q}");
    }
    // With the default config's impulses the simulated accelerometer is heavy-tailed like the
    // robot's; without them it is Gaussian.
    assert!(held_out_ratio(&table, "acc y high-passed excess kurtosis") > 0.25);
    let scratch = common::scratch("calibrate-smooth");
    let smooth = scratch.join("smooth.toml");
    let text = format!(
        "extends = {:?}\nstack = {:?}\n[imu]\nimpulse_probability = 0.0\n",
        common::config("datagen.toml"),
        common::config("stack.toml")
    );
    std::fs::write(&smooth, text).unwrap();
    let output = calibrate_config(&smooth, &real, &on);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    assert!(held_out_ratio(&String::from_utf8_lossy(&output.stdout), "acc y high-passed excess kurtosis") < 0.25);

    // A log that is not there is refused by name.
    let output = calibrate(&real, &["--calibrate-on", "no_such_log"]);
    assert!(!output.status.success());
    assert!(String::from_utf8_lossy(&output.stderr).contains("--calibrate-on no_such_log"));
}
