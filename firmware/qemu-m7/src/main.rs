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
use snn_infer::artifact::{Aligned, Artifact};
use snn_infer::cascade::{Cascade, NetworkController, NetworkEstimator};
use snn_infer::cpg::CpgConfig;
use snn_infer::profile::{CascadeProfile, Clock, Feed, Flight, profile_at_rate, profile_cascade};
use snn_infer::pwm::{ServoConfig, ServoPair};
use snn_infer::runtime::{AnnArrays, DenseAnn, DenseSnn, EventSnn, LifArrays};

include!(concat!(env!("OUT_DIR"), "/sizes.rs"));

static SNN_BLOB: &Aligned<[u8]> = &Aligned(*include_bytes!(concat!(env!("OUT_DIR"), "/snn.snn")));
static SNN_FLIGHT: &Aligned<[u8]> = &Aligned(*include_bytes!(concat!(env!("OUT_DIR"), "/snn.flight")));
static ANN_BLOB: &Aligned<[u8]> = &Aligned(*include_bytes!(concat!(env!("OUT_DIR"), "/ann.snn")));
static ANN_FLIGHT: &Aligned<[u8]> = &Aligned(*include_bytes!(concat!(env!("OUT_DIR"), "/ann.flight")));

/// SysTick ticks per instruction under `-icount shift=0` (25 MHz SysTick, 1 ns/instruction).
const INSTRUCTIONS_PER_TICK: u32 = 40;
const CONTROL_PERIOD_S: f32 = 0.01;
/// Steps per spike-rate probe in the bisection.
const RATE_STEPS: usize = 300;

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

/// SysTick (24-bit, counting down) extended to a monotonic instruction count.
struct SysTickClock {
    last: u32,
    instructions: u64,
}

impl SysTickClock {
    fn new() -> Self {
        SysTickClock { last: SYST::get_current(), instructions: 0 }
    }
}

impl Clock for SysTickClock {
    fn now(&mut self) -> u64 {
        let current = SYST::get_current();
        let elapsed = self.last.wrapping_sub(current) & 0x00FF_FFFF;
        self.last = current;
        self.instructions += u64::from(elapsed) * u64::from(INSTRUCTIONS_PER_TICK);
        self.instructions
    }
}

fn percent(per_mille: u32) -> (u32, u32) {
    (per_mille / 10, per_mille % 10)
}

fn report(name: &str, profile: &CascadeProfile, ram_bytes: usize) {
    hprintln!(
        "{:<18} {:>8} instructions/step  RAM {} B  max |error| {:e} (scaled)",
        name,
        profile.ticks_per_step,
        ram_bytes,
        profile.max_error_scaled
    );
    for (network, rates) in [("estimator", &profile.estimator), ("controller", &profile.controller)] {
        for (layer, rate) in rates.per_mille[..rates.layers].iter().enumerate() {
            let (whole, tenth) = percent(*rate);
            hprintln!("{:<18}   {} layer {} spike rate {}.{}%", "", network, layer, whole, tenth);
        }
    }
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
            halt()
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
    let flight = Flight::new(f32s(SNN_FLIGHT), SNN_CTRL_INPUTS, SNN_CTRL_OUTPUTS).unwrap();
    let mut clock = SysTickClock::new();
    let ram = size_of::<
        Cascade<NetworkEstimator<'_, Event<'_, SNN_EST_NEURONS>>, NetworkController<'_, Event<'_, SNN_CTRL_NEURONS>>>,
    >();
    report("event-driven SNN", &profile_cascade(&mut cascade!(Event), &flight, &mut clock), ram);
    report("dense SNN", &profile_cascade(&mut cascade!(Dense), &flight, &mut clock), ram);
    hprintln!("event-driven SNN across spike rates (each network's recorded inputs scaled):");
    let mut est = Event::<SNN_EST_NEURONS>::new(estimator, LifArrays::new()).unwrap();
    let mut ctrl = Event::<SNN_CTRL_NEURONS>::new(controller, LifArrays::new()).unwrap();
    for target_per_mille in [0u32, 50, 100, 200] {
        let e =
            profile_at_rate(&mut est, &estimator, &flight, Feed::Estimator, target_per_mille, RATE_STEPS, &mut clock);
        let c = profile_at_rate(
            &mut ctrl,
            &controller,
            &flight,
            Feed::Controller,
            target_per_mille,
            RATE_STEPS,
            &mut clock,
        );
        let ((ew, et), (cw, ct)) = (percent(e.rate_per_mille), percent(c.rate_per_mille));
        hprintln!(
            "  target {}%: estimator {} + controller {} = {} instructions/step (rates {}.{}% / {}.{}%)",
            target_per_mille / 10,
            e.ticks_per_step,
            c.ticks_per_step,
            e.ticks_per_step + c.ticks_per_step,
            ew,
            et,
            cw,
            ct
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
        let flight = Flight::new(f32s(ANN_FLIGHT), ANN_CTRL_INPUTS, ANN_CTRL_OUTPUTS).unwrap();
        report("dense ANN", &profile_cascade(&mut ann, &flight, &mut clock), ram);
    }
    debug::exit(debug::EXIT_SUCCESS);
    halt()
}

#[panic_handler]
fn panic(info: &core::panic::PanicInfo) -> ! {
    hprintln!("panic: {}", info);
    debug::exit(debug::EXIT_FAILURE);
    halt()
}

/// After semihosting exit (which QEMU honours at once).
fn halt() -> ! {
    loop {
        cortex_m::asm::wfi();
    }
}
