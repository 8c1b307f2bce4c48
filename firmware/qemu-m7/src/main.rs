//! The exported cascade on an emulated Cortex-M7 (QEMU `mps2-an500`), with its cost.
//!
//! For each runtime (event-driven SNN, dense SNN, and the ANN cascade when one is embedded)
//! it flies the embedded recorded flight through the whole onboard cascade — estimator,
//! controller, CPG, servos — and prints, over semihosting: instructions per control step
//! (SysTick under `-icount shift=0`: one tick is 40 instructions), mean spike rate per layer,
//! the largest difference from the trained model's controller output (scaled units), and the
//! flash and RAM the cascade uses. Then the event-driven cost across spike rates: each
//! network alone, its recorded inputs scaled by the gain that brings its mean spike rate to
//! 5, 10 or 20% (found by bisection), estimator and controller costs summed.

#![no_std]
#![no_main]

use core::mem::size_of;

use cortex_m::peripheral::SYST;
use cortex_m::peripheral::syst::SystClkSource;
use cortex_m_rt::entry;
use cortex_m_semihosting::{debug, hprintln};
use snn_infer::artifact::{Aligned, Artifact, Network};
use snn_infer::cascade::{Cascade, NetworkController, NetworkEstimator};
use snn_infer::cpg::CpgConfig;
use snn_infer::flight::{Command, ImuSample};
use snn_infer::pwm::{ServoConfig, ServoPair};
use snn_infer::runtime::{AnnArrays, DenseAnn, DenseSnn, EventSnn, LifArrays, NetworkRuntime};
use snn_infer::stack::References;

include!(concat!(env!("OUT_DIR"), "/sizes.rs"));

static SNN_BLOB: &Aligned<[u8]> = &Aligned(*include_bytes!(concat!(env!("OUT_DIR"), "/snn.snn")));
static SNN_FLIGHT: &Aligned<[u8]> = &Aligned(*include_bytes!(concat!(env!("OUT_DIR"), "/snn.flight")));
static ANN_BLOB: &Aligned<[u8]> = &Aligned(*include_bytes!(concat!(env!("OUT_DIR"), "/ann.snn")));
static ANN_FLIGHT: &Aligned<[u8]> = &Aligned(*include_bytes!(concat!(env!("OUT_DIR"), "/ann.flight")));

/// SysTick ticks per instruction under `-icount shift=0` (25 MHz SysTick, 1 ns/instruction).
const INSTRUCTIONS_PER_TICK: u32 = 40;
const CONTROL_PERIOD_S: f32 = 0.01;

/// The robot's CPG and servos (configs/stack.toml).
fn actuation() -> (snn_infer::cpg::Cpg, ServoPair) {
    let cpg = CpgConfig { amplitude_deg: 64.4, frequency_hz: 3.25, initial_phase_rad: 0.0 }.init(CONTROL_PERIOD_S);
    let left = ServoConfig {
        center_us: 1400.0,
        us_per_deg: 11.0,
        trim_deg: 3.04,
        stroke_step_deg: 1.0,
        min_us: 500.0,
        max_us: 2500.0,
    };
    let right = ServoConfig { center_us: 1600.0, us_per_deg: -11.0, trim_deg: -2.93, ..left };
    (cpg, ServoPair { left, right })
}

fn ticks_since(start: u32) -> u32 {
    start.wrapping_sub(SYST::get_current()) & 0x00FF_FFFF
}

/// What one run measured.
struct Run {
    instructions_per_step: u32,
    /// Mean spikes per step and neuron, per layer (estimator layers, then controller), ‰.
    rates_per_mille: [u32; 4],
    layers: usize,
    max_error_scaled: f32,
}

/// Flies `flight` through `cascade` with the IMU multiplied by `gain`.
fn fly<E: NetworkRuntime, C: NetworkRuntime>(
    cascade: &mut Cascade<NetworkEstimator<'_, E>, NetworkController<'_, C>>,
    flight: &[f32],
    inputs: usize,
    outputs: usize,
    gain: f32,
) -> Run {
    let stride = 8 + inputs + outputs;
    let steps = flight.len() / stride;
    let (estimator, controller) = (*cascade.estimator.network(), *cascade.controller.network());
    let layer_sizes = |n: &Network<'_>| {
        let mut sizes = [0usize; 4];
        for (s, l) in sizes.iter_mut().zip(n.layers()) {
            *s = l.neurons;
        }
        (sizes, n.layers().len())
    };
    let ((estimator_sizes, estimator_layers), (controller_sizes, controller_layers)) =
        (layer_sizes(&estimator), layer_sizes(&controller));
    let mut spikes = [0u32; 4];
    let mut ticks: u64 = 0;
    let mut worst = 0.0_f32;
    for k in 0..steps {
        let row = &flight[k * stride..(k + 1) * stride];
        let imu = ImuSample {
            gyro_dps: [row[0] * gain, row[1] * gain, row[2] * gain],
            acc_g: [row[3] * gain, row[4] * gain, row[5] * gain],
        };
        let reference = |v: f32| if v.is_nan() { None } else { Some(v) };
        let references = References { pitch_deg: reference(row[6]), yaw_deg: reference(row[7]) };
        let start = SYST::get_current();
        let output = cascade.step(&imu, &references);
        ticks += u64::from(ticks_since(start));
        for l in 0..estimator_layers {
            spikes[l] += cascade.estimator.runtime().activity(l) as u32;
        }
        for l in 0..controller_layers {
            spikes[estimator_layers + l] += cascade.controller.runtime().activity(l) as u32;
        }
        if gain == 1.0 {
            let values: [f32; 2] = match output.command {
                Command::Offsets(o) => [
                    if controller.output_channel(0) == snn_infer::artifact::Channel::OffsetYaw {
                        o.yaw_deg
                    } else {
                        o.pitch_deg
                    },
                    o.yaw_deg,
                ],
                Command::Pulses(p) => [p.left_us, p.right_us],
            };
            for o in 0..outputs {
                worst = worst.max(((values[o] - row[8 + inputs + o]) * controller.output_scale[o]).abs());
            }
        }
    }
    let layers = estimator_layers + controller_layers;
    let mut rates_per_mille = [0u32; 4];
    for l in 0..layers {
        let neurons = if l < estimator_layers { estimator_sizes[l] } else { controller_sizes[l - estimator_layers] };
        rates_per_mille[l] = (u64::from(spikes[l]) * 1000 / (steps as u64 * neurons as u64).max(1)) as u32;
    }
    Run {
        instructions_per_step: (ticks * u64::from(INSTRUCTIONS_PER_TICK) / steps.max(1) as u64) as u32,
        rates_per_mille,
        layers,
        max_error_scaled: worst,
    }
}

/// Runs `runtime` alone over the columns `first..first + count` of `flight` scaled by `gain`:
/// (instructions per step, mean spike rate over its hidden neurons in ‰).
fn network_run<R: NetworkRuntime>(
    runtime: &mut R,
    flight: &[f32],
    stride: usize,
    first: usize,
    count: usize,
    gain: f32,
    steps: usize,
) -> (u32, u32) {
    runtime.reset();
    let mut input = [0.0_f32; 16];
    let mut output = [0.0_f32; 16];
    let (mut ticks, mut spikes, mut neurons_steps) = (0u64, 0u64, 0u64);
    for k in 0..steps.min(flight.len() / stride) {
        let row = &flight[k * stride..(k + 1) * stride];
        for (x, v) in input.iter_mut().zip(&row[first..first + count]) {
            *x = v * gain;
        }
        let start = SYST::get_current();
        runtime.step(&input[..count], &mut output);
        ticks += u64::from(ticks_since(start));
        for l in 0..4 {
            spikes += runtime.activity(l) as u64;
        }
        neurons_steps += 1;
    }
    let instructions = (ticks * u64::from(INSTRUCTIONS_PER_TICK) / neurons_steps.max(1)) as u32;
    (instructions, spikes as u32)
}

/// The cost at the input gain that brings the network's mean spike rate to `target` ‰.
fn at_rate<R: NetworkRuntime>(
    runtime: &mut R,
    neurons: usize,
    flight: &[f32],
    stride: usize,
    first: usize,
    count: usize,
    target: u32,
) -> (u32, u32) {
    const STEPS: usize = 300;
    let rate = |runtime: &mut R, gain: f32| {
        let (_, spikes) = network_run(runtime, flight, stride, first, count, gain, STEPS);
        (u64::from(spikes) * 1000 / (STEPS as u64 * neurons as u64)) as u32
    };
    let (mut low, mut high) = (0.0_f32, 8.0_f32);
    if target > 0 {
        for _ in 0..14 {
            let middle = 0.5 * (low + high);
            if rate(runtime, middle) < target { low = middle } else { high = middle }
        }
    }
    let gain = if target == 0 { 0.0 } else { 0.5 * (low + high) };
    let (instructions, _) = network_run(runtime, flight, stride, first, count, gain, STEPS);
    (instructions, rate(runtime, gain))
}

fn report(name: &str, run: &Run, ram_bytes: usize) {
    let r = &run.rates_per_mille;
    hprintln!(
        "{:<18} {:>8} instructions/step  spike rates {}.{}% {}.{}% {}.{}% {}.{}%  RAM {} B  max |error| {:e}",
        name,
        run.instructions_per_step,
        r[0] / 10,
        r[0] % 10,
        r[1] / 10,
        r[1] % 10,
        r[2] / 10,
        r[2] % 10,
        r[3] / 10,
        r[3] % 10,
        ram_bytes,
        run.max_error_scaled
    );
    let _ = run.layers;
}

fn f32s(blob: &'static Aligned<[u8]>) -> &'static [f32] {
    bytemuck::cast_slice(&blob.0)
}

#[entry]
fn main() -> ! {
    let mut peripherals = cortex_m::Peripherals::take().unwrap();
    peripherals.SYST.set_clock_source(SystClkSource::Core);
    peripherals.SYST.set_reload(0x00FF_FFFF);
    peripherals.SYST.clear_current();
    peripherals.SYST.enable_counter();

    let artifact = match Artifact::parse(&SNN_BLOB.0) {
        Ok(a) => a,
        Err(e) => {
            hprintln!("artifact refused: {}", e);
            debug::exit(debug::EXIT_FAILURE);
            loop {}
        }
    };
    let (estimator, controller) = (artifact.estimator().unwrap(), artifact.controller().unwrap());
    hprintln!("spiking cascade: artifact {} B in flash, {} flight steps", SNN_BLOB.0.len(), SNN_STEPS);

    type Event<'a, const N: usize> = EventSnn<'a, LifArrays<N>>;
    type Dense<'a, const N: usize> = DenseSnn<'a, LifArrays<N>>;
    macro_rules! cascade {
        ($runtime:ident) => {{
            let (cpg, servos) = actuation();
            let e = NetworkEstimator::new(
                estimator,
                $runtime::<SNN_EST_NEURONS>::new(estimator, LifArrays::new()).unwrap(),
                CONTROL_PERIOD_S,
            )
            .unwrap();
            let c = NetworkController::new(
                controller,
                $runtime::<SNN_CTRL_NEURONS>::new(controller, LifArrays::new()).unwrap(),
            )
            .unwrap();
            Cascade::new(e, c, cpg, servos)
        }};
    }
    let flight = f32s(SNN_FLIGHT);
    let mut event = cascade!(Event);
    let ram = size_of::<
        Cascade<NetworkEstimator<'_, Event<'_, SNN_EST_NEURONS>>, NetworkController<'_, Event<'_, SNN_CTRL_NEURONS>>>,
    >();
    report("event-driven SNN", &fly(&mut event, flight, SNN_CTRL_INPUTS, SNN_CTRL_OUTPUTS, 1.0), ram);
    let mut dense = cascade!(Dense);
    report("dense SNN", &fly(&mut dense, flight, SNN_CTRL_INPUTS, SNN_CTRL_OUTPUTS, 1.0), ram);
    hprintln!("event-driven SNN across spike rates (each network's inputs scaled):");
    let stride = 8 + SNN_CTRL_INPUTS + SNN_CTRL_OUTPUTS;
    for target_per_mille in [0u32, 50, 100, 200] {
        let mut est = Event::<SNN_EST_NEURONS>::new(estimator, LifArrays::new()).unwrap();
        let mut ctrl = Event::<SNN_CTRL_NEURONS>::new(controller, LifArrays::new()).unwrap();
        let (e_cost, e_rate) = at_rate(&mut est, estimator.hidden_neurons(), flight, stride, 0, 6, target_per_mille);
        let (c_cost, c_rate) =
            at_rate(&mut ctrl, controller.hidden_neurons(), flight, stride, 8, SNN_CTRL_INPUTS, target_per_mille);
        hprintln!(
            "  target {}%: estimator {} + controller {} = {} instructions/step (rates {}.{}% / {}.{}%)",
            target_per_mille / 10,
            e_cost,
            c_cost,
            e_cost + c_cost,
            e_rate / 10,
            e_rate % 10,
            c_rate / 10,
            c_rate % 10
        );
    }

    if ANN_PRESENT {
        let artifact = Artifact::parse(&ANN_BLOB.0).unwrap();
        let (estimator, controller) = (artifact.estimator().unwrap(), artifact.controller().unwrap());
        let (cpg, servos) = actuation();
        let e = NetworkEstimator::new(
            estimator,
            DenseAnn::new(estimator, AnnArrays::<ANN_EST_NEURONS>::new()).unwrap(),
            CONTROL_PERIOD_S,
        )
        .unwrap();
        let c = NetworkController::new(
            controller,
            DenseAnn::new(controller, AnnArrays::<ANN_CTRL_NEURONS>::new()).unwrap(),
        )
        .unwrap();
        let mut ann = Cascade::new(e, c, cpg, servos);
        hprintln!("ANN cascade: artifact {} B in flash", ANN_BLOB.0.len());
        let ram = size_of::<
            Cascade<
                NetworkEstimator<'_, DenseAnn<'_, AnnArrays<ANN_EST_NEURONS>>>,
                NetworkController<'_, DenseAnn<'_, AnnArrays<ANN_CTRL_NEURONS>>>,
            >,
        >();
        report("dense ANN", &fly(&mut ann, f32s(ANN_FLIGHT), ANN_CTRL_INPUTS, ANN_CTRL_OUTPUTS, 1.0), ram);
    }
    debug::exit(debug::EXIT_SUCCESS);
    loop {}
}

#[panic_handler]
fn panic(info: &core::panic::PanicInfo) -> ! {
    hprintln!("panic: {}", info);
    debug::exit(debug::EXIT_FAILURE);
    loop {}
}
