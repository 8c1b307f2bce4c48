//! Embeds the exported cascades and their parity flights, and derives the runtimes' sizes
//! from the artifacts — so an artifact that does not parse, or whose networks do not fit the
//! cascade, fails the build.
//!
//! `SNN_ARTIFACT` (default `../../artifacts/snn-cascade.snn`) must be a spiking cascade
//! (estimator + controller); `ANN_ARTIFACT` (default `../../artifacts/ann-cascade.snn`) is
//! an optional ANN cascade, `FIXED_ARTIFACT` (default `../../artifacts/fixed-cascade.snn`)
//! an optional fixed-point spiking one (`snn-train export --quantize`). Each is exported by
//! `snn-train export`, with its parity flight (`.flight`, the rows
//! `snn_infer::profile::Flight` reads) beside it.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use snn_infer::artifact::{ArtifactBuf, Network, NeuronKind};
use snn_infer::onboard::OnboardConfig;
use snn_infer::profile::{Feed, Flight, LEADING, threshold_factor_for_rate};

/// Flight steps embedded for the measurement.
const STEPS: usize = 1000;

fn embed(name: &str, kind: NeuronKind, variable: &str, default: &str, required: bool, out: &Path, sizes: &mut String) {
    println!("cargo:rerun-if-env-changed={variable}");
    // An artifact named explicitly must be there.
    let required = required || std::env::var_os(variable).is_some();
    let path = std::env::var(variable).map(PathBuf::from).unwrap_or_else(|_| PathBuf::from(default));
    println!("cargo:rerun-if-changed={}", path.display());
    let upper = name.to_uppercase();
    let Ok(bytes) = std::fs::read(&path) else {
        assert!(
            !required,
            "{}: not found; export a cascade there first (docs/deploy.md) or set {variable}",
            path.display()
        );
        writeln!(sizes, "pub const {upper}_PRESENT: bool = false;").unwrap();
        if kind.is_spiking() {
            writeln!(sizes, "static {upper}_RATE_VARIANTS: [RateVariant; 0] = [];").unwrap();
        }
        for (suffix, value) in
            [("EST_NEURONS", 1), ("CTRL_NEURONS", 1), ("CTRL_INPUTS", 1), ("CTRL_OUTPUTS", 1), ("STEPS", 0)]
        {
            writeln!(sizes, "pub const {upper}_{suffix}: usize = {value};").unwrap();
        }
        std::fs::write(out.join(format!("{name}.snn")), [0u8; 4]).unwrap();
        std::fs::write(out.join(format!("{name}.flight")), [0u8; 4]).unwrap();
        return;
    };
    let buffer = ArtifactBuf::new(&bytes);
    let artifact = buffer.parse().unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let (Some(estimator), Some(controller)) = (artifact.estimator(), artifact.controller()) else {
        panic!("{}: a cascade needs an estimator and a controller", path.display());
    };
    assert!(estimator.kind == kind && controller.kind == kind, "{}: expected {kind:?} networks", path.display());
    let flight_path = path.with_extension("flight");
    println!("cargo:rerun-if-changed={}", flight_path.display());
    let raw = std::fs::read(&flight_path)
        .unwrap_or_else(|e| panic!("{}: {e} (export writes it beside the artifact)", flight_path.display()));
    let stride = LEADING + controller.inputs() + controller.outputs();
    let rows = Flight::rows_from_le_bytes(&raw, controller.inputs(), controller.outputs()).unwrap_or_else(|| {
        panic!(
            "{}: not whole rows of {stride} values for this artifact's controller (re-export)",
            flight_path.display()
        )
    });
    let flight = &rows[..rows.len().min(STEPS * stride)];
    let steps = flight.len() / stride;
    std::fs::write(out.join(format!("{name}.snn")), &bytes).unwrap();
    std::fs::write(
        out.join(format!("{name}.flight")),
        flight.iter().flat_map(|v| v.to_le_bytes()).collect::<Vec<u8>>(),
    )
    .unwrap();
    if kind.is_spiking() {
        rate_variants(name, &estimator, &controller, artifact.onboard(), flight, out, sizes);
    }
    writeln!(sizes, "pub const {upper}_PRESENT: bool = true;").unwrap();
    writeln!(sizes, "pub const {upper}_EST_NEURONS: usize = {};", estimator.hidden_neurons()).unwrap();
    writeln!(sizes, "pub const {upper}_CTRL_NEURONS: usize = {};", controller.hidden_neurons()).unwrap();
    writeln!(sizes, "pub const {upper}_CTRL_INPUTS: usize = {};", controller.inputs()).unwrap();
    writeln!(sizes, "pub const {upper}_CTRL_OUTPUTS: usize = {};", controller.outputs()).unwrap();
    writeln!(sizes, "pub const {upper}_STEPS: usize = {steps};").unwrap();
}

/// Spike-rate targets of the event-driven sweep, ‰.
const RATE_TARGETS: [u32; 3] = [50, 100, 200];

/// For each target rate, the estimator and controller with their thresholds scaled to reach
/// it on the embedded flight (equivalently, their weights divided), embedded as artifacts.
fn rate_variants(
    name: &str,
    estimator: &Network<'_>,
    controller: &Network<'_>,
    onboard: &OnboardConfig,
    rows: &[f32],
    out: &Path,
    sizes: &mut String,
) {
    let flight = Flight::new(rows, controller.inputs(), controller.outputs()).expect("whole rows");
    let upper = name.to_uppercase();
    writeln!(sizes, "static {upper}_RATE_VARIANTS: [RateVariant; {}] = [", RATE_TARGETS.len()).unwrap();
    for target in RATE_TARGETS {
        let mut fields = Vec::new();
        for (network, feed, part) in
            [(estimator, Feed::Estimator, "estimator"), (controller, Feed::Controller, "controller")]
        {
            let (factor, bytes) = threshold_factor_for_rate(network, onboard, &flight, feed, target, flight.steps())
                .unwrap_or_else(|e| panic!("{part} at {target}‰: {e}"));
            let file = format!("{name}_rate{target}_{part}.snn");
            std::fs::write(out.join(&file), bytes).unwrap();
            fields.push(format!(
                "{part}_threshold_factor: {factor:?}, {part}: &Aligned(*include_bytes!(concat!(env!(\"OUT_DIR\"), \"/{file}\")))"
            ));
        }
        writeln!(sizes, "    RateVariant {{ target_per_mille: {target}, {} }},", fields.join(", ")).unwrap();
    }
    writeln!(sizes, "];").unwrap();
}

fn main() {
    let out = PathBuf::from(std::env::var("OUT_DIR").unwrap());
    // The board's memory map, as the linker script of its runtime crate expects it.
    let memory = match std::env::var("CARGO_CFG_TARGET_ARCH").as_deref() {
        Ok("arm") => "memory-m7.x",
        Ok("riscv32") => "memory-rv32.x",
        other => panic!("no QEMU board for target arch {other:?}: build with `cargo run-m7` or `cargo run-rv32`"),
    };
    std::fs::copy(memory, out.join("memory.x")).unwrap();
    println!("cargo:rustc-link-search={}", out.display());
    println!("cargo:rerun-if-changed={memory}");
    let mut sizes = String::new();
    embed("snn", NeuronKind::Spiking, "SNN_ARTIFACT", "../../artifacts/snn-cascade.snn", true, &out, &mut sizes);
    embed("ann", NeuronKind::Relu, "ANN_ARTIFACT", "../../artifacts/ann-cascade.snn", false, &out, &mut sizes);
    let fixed = "../../artifacts/fixed-cascade.snn";
    embed("fixed", NeuronKind::FixedSpiking, "FIXED_ARTIFACT", fixed, false, &out, &mut sizes);
    std::fs::write(out.join("sizes.rs"), sizes).unwrap();
}
