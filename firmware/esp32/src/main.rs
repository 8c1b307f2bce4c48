//! The exported spiking cascade flying the robot on an ESP32 flight controller: the ESP32-S3
//! (Xtensa, with an FPU) or the ESP32-C3 (RISC-V, no FPU), one chip feature each.
//!
//! A timer interrupt at the artifact's sample rate reads one sample from the 6-axis I2C IMU,
//! maps it to body axes, subtracts the start-up gyro bias and runs one cascade step (input
//! guard → event-driven SNN estimator → SNN controller → CPG → servos), then writes both wing
//! servo pulses to LEDC PWM. The main loop prints a status line once a second. Everything
//! but the wiring — sample rate, IMU mounting, gyro-bias calibration, CPG, servo calibration
//! and limits, failsafe — comes from the artifact, as `snn-train export` wrote it from the
//! stack config.
//!
//! Written against esp-hal 1.2.2 (esp-backtrace 0.20, esp-println 0.18,
//! esp-bootloader-esp-idf 0.6). CI builds the ESP32-C3 variant with stable Rust; the S3 one
//! needs espup's Xtensa toolchain.

#![no_std]
#![no_main]

#[cfg(not(any(feature = "esp32s3", feature = "esp32c3")))]
compile_error!("pick the chip: `cargo build-c3` (ESP32-C3) or `cargo +esp build-s3` (ESP32-S3)");
#[cfg(all(feature = "esp32s3", feature = "esp32c3"))]
compile_error!("one chip at a time: the features esp32s3 and esp32c3 exclude each other");

use core::cell::RefCell;
use core::fmt::Debug;

use critical_section::Mutex;
use embedded_hal::pwm::SetDutyCycle;
use esp_backtrace as _;
use esp_hal::i2c::master::{Config as I2cConfig, Error as I2cError, I2c, SoftwareTimeout};
use esp_hal::ledc::channel::{
    self as ledc_channel, Channel as LedcChannel, ChannelIFace, config::Config as ChannelConfig,
};
use esp_hal::ledc::timer::{
    self as ledc_timer, LSClockSource, TimerIFace, config::Config as TimerConfig, config::Duty,
};
use esp_hal::ledc::{LSGlobalClkSource, Ledc, LowSpeed};
use esp_hal::time::{Duration, Instant, Rate};
use esp_hal::timer::{PeriodicTimer, timg::TimerGroup};
use esp_hal::{Blocking, clock::CpuClock, gpio::DriveMode, handler, main};
use esp_println::println;
use snn_infer::artifact::{Aligned, Artifact, ArtifactError};
use snn_infer::cascade::{Cascade, NetworkController, NetworkEstimator};
use snn_infer::channel::Channel;
use snn_infer::failsafe::Health;
#[cfg(fixed_point)]
use snn_infer::fixed::FixedEventSnn;
use snn_infer::flight::{ImuSample, References};
use snn_infer::gyro_bias::GyroBias;
use snn_infer::mounting::Mounting;
use snn_infer::onboard::OnboardConfig;
use snn_infer::pwm::{Pulses, ServoPair};
#[cfg(not(fixed_point))]
use snn_infer::runtime::EventSnn;
use snn_infer::runtime::LifArrays;
use static_cell::StaticCell;

esp_bootloader_esp_idf::esp_app_desc!();

// Wiring, per chip: `(IMU SDA, IMU SCL, left servo, right servo)` — the IMU on I2C0 at
// 400 kHz, the wing servo signals on LEDC channels 0 and 1. None is a strapping, flash/PSRAM,
// USB or console pin of its chip (the S3's IMU pins, GPIO8/9, are strapping pins on the C3).
#[cfg(feature = "esp32s3")]
const CHIP: &str = "ESP32-S3";
#[cfg(feature = "esp32s3")]
macro_rules! pins {
    ($p:ident) => {
        ($p.GPIO8, $p.GPIO9, $p.GPIO4, $p.GPIO5)
    };
}
#[cfg(feature = "esp32c3")]
const CHIP: &str = "ESP32-C3";
#[cfg(feature = "esp32c3")]
macro_rules! pins {
    ($p:ident) => {
        ($p.GPIO6, $p.GPIO7, $p.GPIO4, $p.GPIO5)
    };
}

const REPORT_PERIOD: Duration = Duration::from_secs(1);

// IMU: the MPU-6000/6050/ICM-20602 register map.
const IMU_ADDRESS: u8 = 0x68;
const IMU_I2C_KHZ: u32 = 400;
const REG_GYRO_CONFIG: u8 = 0x1B;
const REG_ACCEL_CONFIG: u8 = 0x1C;
const REG_ACCEL_XOUT_H: u8 = 0x3B;
const REG_PWR_MGMT_1: u8 = 0x6B;
const GYRO_FS_2000_DPS: u8 = 0x18;
const ACCEL_FS_8_G: u8 = 0x10;
const GYRO_LSB_PER_DPS: f32 = 16.4;
const ACC_LSB_PER_G: f32 = 4096.0;
/// A 14-byte burst takes about 0.4 ms at 400 kHz; give up well inside the 10 ms step.
const IMU_TIMEOUT_MS: u64 = 2;
/// Control periods to wait after waking the IMU: its gyro needs ~30 ms to give valid rates.
const IMU_SETTLE_STEPS: u32 = 10;

const SERVO_PWM_HZ: u32 = 50;
const SERVO_PERIOD_US: f32 = 1e6 / SERVO_PWM_HZ as f32;

/// What a failed read feeds the cascade: its guard holds the last good sample (for at most
/// the artifact's hold limit, then parks the wings) and counts the reject.
const NO_SAMPLE: ImuSample = ImuSample { gyro_dps: [f32::NAN; 3], acc_g: [f32::NAN; 3] };

include!(concat!(env!("OUT_DIR"), "/sizes.rs"));

/// The event-driven runtime of the embedded cascade's kind (build.rs).
#[cfg(not(fixed_point))]
type Snn<const N: usize> = EventSnn<'static, LifArrays<N>>;
#[cfg(fixed_point)]
type Snn<const N: usize> = FixedEventSnn<'static, LifArrays<N, i32>>;
type SnnCascade = Cascade<NetworkEstimator<Snn<EST_NEURONS>>, NetworkController<Snn<CTRL_NEURONS>>>;

static ARTIFACT: &Aligned<[u8]> = &Aligned(*include_bytes!(concat!(env!("OUT_DIR"), "/cascade.snn")));
/// The servo channels borrow their LEDC timer for as long as they live: for ever.
static SERVO_PWM_TIMER: StaticCell<ledc_timer::Timer<'static, LowSpeed>> = StaticCell::new();
/// Everything the control interrupt touches, handed over by `main` once set up.
static CONTROL: Mutex<RefCell<Option<Control>>> = Mutex::new(RefCell::new(None));

/// The control loop's state, owned by the interrupt once the loop runs.
struct Control {
    timer: PeriodicTimer<'static, Blocking>,
    imu: Imu,
    servos: Servos,
    cascade: SnnCascade,
    /// Level in pitch, the heading held: a real flight takes these from the radio link.
    references: References,
    status: Status,
}

/// What the main loop reports.
#[derive(Clone, Copy)]
struct Status {
    steps: u32,
    /// The cascade's input guard: rejected samples and references, failsafe entries.
    health: Health,
    servo_errors: u32,
    /// Longest step so far (IMU read included), against the control period.
    max_step_us: u64,
    pulses: Pulses,
}

impl Control {
    fn step(&mut self) {
        let start = Instant::now();
        let imu = self.imu.read().unwrap_or(NO_SAMPLE);
        let pulses = self.cascade.step(&imu, &self.references).actuation.pulses;
        if self.servos.write(pulses).is_err() {
            self.status.servo_errors = self.status.servo_errors.saturating_add(1);
        }
        let status = &mut self.status;
        status.steps = status.steps.wrapping_add(1);
        status.health = self.cascade.health();
        status.pulses = pulses;
        status.max_step_us = status.max_step_us.max(start.elapsed().as_micros());
    }
}

/// The control interrupt (TIMG0 timer 0, once per control period): one cascade step.
#[handler]
fn control_tick() {
    critical_section::with(|cs| {
        if let Some(control) = CONTROL.borrow_ref_mut(cs).as_mut() {
            control.timer.clear_interrupt();
            control.step();
        }
    });
}

/// The IMU on I2C, with its mounting and start-up gyro bias.
struct Imu {
    i2c: I2c<'static, Blocking>,
    mounting: Mounting,
    bias: GyroBias,
}

impl Imu {
    /// Wakes the IMU and sets ±2000 dps and ±8 g full scale (an absent IMU fails the first write).
    fn new(mut i2c: I2c<'static, Blocking>, onboard: &OnboardConfig) -> Result<Self, I2cError> {
        for (register, value) in
            [(REG_PWR_MGMT_1, 0x00), (REG_GYRO_CONFIG, GYRO_FS_2000_DPS), (REG_ACCEL_CONFIG, ACCEL_FS_8_G)]
        {
            i2c.write(IMU_ADDRESS, &[register, value])?;
        }
        Ok(Imu { i2c, mounting: onboard.mounting, bias: onboard.gyro_bias.init() })
    }

    /// One sample in body axes, bias-corrected; `NO_SAMPLE` while the bias is still averaged.
    fn read(&mut self) -> Result<ImuSample, I2cError> {
        let mut raw = [0u8; 14];
        self.i2c.write_read(IMU_ADDRESS, &[REG_ACCEL_XOUT_H], &mut raw)?;
        let mut words = [0.0f32; 7];
        for (word, bytes) in words.iter_mut().zip(raw.as_chunks::<2>().0) {
            *word = f32::from(i16::from_be_bytes(*bytes));
        }
        let [ax, ay, az, _temperature, gx, gy, gz] = words;
        let acc_g = self.mounting.body_from_fc([ax, ay, az].map(|v| v / ACC_LSB_PER_G));
        let gyro_dps = self.mounting.body_from_fc([gx, gy, gz].map(|v| v / GYRO_LSB_PER_DPS));
        Ok(self.bias.correct(gyro_dps).map_or(NO_SAMPLE, |gyro_dps| ImuSample { gyro_dps, acc_g }))
    }
}

/// The two wing servos on LEDC PWM.
struct Servos {
    left: LedcChannel<'static, LowSpeed>,
    right: LedcChannel<'static, LowSpeed>,
    /// Calibration and limits, from the artifact.
    config: ServoPair,
}

// SAFETY: a `Channel` is not `Send` only because it holds shared references to the LEDC
// registers and to its LEDC timer (static, configured once before). The servos move once into
// `CONTROL` and are touched only inside its critical section, never from two contexts at once.
unsafe impl Send for Servos {}

impl Servos {
    fn write(&mut self, pulses: Pulses) -> Result<(), ledc_channel::Error> {
        let (left, right) = (&self.config.left, &self.config.right);
        for (channel, pulse_us) in [
            (&mut self.left, left.limit_pulse_us(pulses.left_us)),
            (&mut self.right, right.limit_pulse_us(pulses.right_us)),
        ] {
            let max_duty = channel.max_duty_cycle();
            channel.set_duty_cycle(duty_from_us(pulse_us, max_duty))?;
        }
        Ok(())
    }
}

/// Duty of the 50 Hz servo signal for a pulse width (already within the servo's limits: the
/// cascade keeps them so, and `write` limits them again before they reach a servo).
fn duty_from_us(pulse_us: f32, max_duty: u16) -> u16 {
    (pulse_us / SERVO_PERIOD_US * f32::from(max_duty) + 0.5) as u16
}

/// Parses the embedded artifact and builds the cascade as firmware/qemu does; returns it
/// with the onboard configuration and the references for the channels the controller flies.
fn build_cascade() -> Result<(SnnCascade, OnboardConfig, References), ArtifactError> {
    let artifact = Artifact::parse(&ARTIFACT.0)?;
    let (Some(estimator), Some(controller)) = (artifact.estimator(), artifact.controller()) else {
        return Err(ArtifactError::Malformed("network count"));
    };
    let onboard = *artifact.onboard();
    let e = NetworkEstimator::new(Snn::new(estimator, LifArrays::new())?, &onboard)?;
    let c = NetworkController::new(Snn::new(controller, LifArrays::new())?, &onboard)?;
    let reads = |channel: Channel| controller.input_channels().contains(&channel);
    let references = References {
        pitch_deg: reads(Channel::RefPitch).then_some(0.0),
        yaw_deg: (reads(Channel::RefYaw) || reads(Channel::YawError)).then_some(0.0),
    };
    Ok((Cascade::new(e, c, &onboard), onboard, references))
}

#[main]
fn main() -> ! {
    let peripherals = esp_hal::init(esp_hal::Config::default().with_cpu_clock(CpuClock::max()));

    // The artifact is checked before any actuator moves.
    let (cascade, onboard, references) = or_halt(build_cascade(), "artifact refused");
    println!(
        "{CHIP} spiking cascade: {} B artifact, {EST_NEURONS} + {CTRL_NEURONS} hidden neurons, {} Hz, references {:?}",
        ARTIFACT.0.len(),
        onboard.sample_rate_hz,
        references
    );

    // Servos: one 50 Hz LEDC timer at 14 bits (1.22 µs a step), one channel per wing.
    let mut pwm = Ledc::new(peripherals.LEDC);
    pwm.set_global_slow_clock(LSGlobalClkSource::APBClk);
    let pwm_timer = SERVO_PWM_TIMER.init(pwm.timer::<LowSpeed>(ledc_timer::Number::Timer0));
    let timer_config = TimerConfig {
        duty: Duty::Duty14Bit,
        clock_source: LSClockSource::APBClk,
        frequency: Rate::from_hz(SERVO_PWM_HZ),
    };
    or_halt(pwm_timer.configure(timer_config), "servo PWM timer");
    let pwm_timer: &'static ledc_timer::Timer<'static, LowSpeed> = pwm_timer;
    let (sda, scl, left_pin, right_pin) = pins!(peripherals);
    let mut servos = Servos {
        left: pwm.channel(ledc_channel::Number::Channel0, left_pin),
        right: pwm.channel(ledc_channel::Number::Channel1, right_pin),
        config: onboard.servos,
    };
    let channel_config: ChannelConfig<'static, LowSpeed> =
        ChannelConfig { timer: pwm_timer, duty_pct: 0, drive_mode: DriveMode::PushPull };
    for channel in [&mut servos.left, &mut servos.right] {
        or_halt(channel.configure(channel_config), "servo PWM channel");
    }
    // Wings parked at their centres until the loop runs.
    let parked = onboard.servos.pulses(None);
    or_halt(servos.write(parked), "servo PWM duty");

    let i2c_config = I2cConfig::default()
        .with_frequency(Rate::from_khz(IMU_I2C_KHZ))
        .with_software_timeout(SoftwareTimeout::Transaction(Duration::from_millis(IMU_TIMEOUT_MS)));
    let i2c = or_halt(I2c::new(peripherals.I2C0, i2c_config), "I2C").with_sda(sda).with_scl(scl);
    let mut imu = or_halt(Imu::new(i2c, &onboard), "IMU");

    // The gyro bias is averaged at the loop's own rate while the robot rests.
    let timg0 = TimerGroup::new(peripherals.TIMG0);
    let mut timer = PeriodicTimer::new(timg0.timer0);
    let period_us = (1e6 / onboard.sample_rate_hz + 0.5) as u64;
    or_halt(timer.start(Duration::from_micros(period_us)), "control timer");
    for _ in 0..IMU_SETTLE_STEPS {
        timer.wait();
    }
    println!("calibrating the gyro bias: keep the robot still");
    let mut failed_reads = 0u32;
    while imu.bias.bias_dps().is_none() {
        timer.wait();
        if let Err(e) = imu.read() {
            failed_reads += 1;
            if failed_reads % 100 == 1 {
                println!("IMU read failed ({failed_reads}x): {e}");
            }
        }
    }
    if let Some([x, y, z]) = imu.bias.bias_dps() {
        println!("gyro bias {x:.2} {y:.2} {z:.2} dps (body axes); flying");
    }

    let status = Status { steps: 0, health: cascade.health(), servo_errors: 0, max_step_us: 0, pulses: parked };
    let mut control = Control { timer, imu, servos, cascade, references, status };
    control.timer.set_interrupt_handler(control_tick);
    // Handed over before the interrupt is enabled, so the handler never finds `None`.
    critical_section::with(|cs| {
        control.timer.listen();
        CONTROL.borrow_ref_mut(cs).replace(control);
    });

    loop {
        let report_at = Instant::now() + REPORT_PERIOD;
        while Instant::now() < report_at {
            core::hint::spin_loop();
        }
        if let Some(s) = critical_section::with(|cs| CONTROL.borrow_ref(cs).as_ref().map(|c| c.status)) {
            let h = s.health;
            println!(
                "step {} | held samples {} | rejected references {} | failsafe entries {}{} | servo errors {} | \
                 max step {} us of {} | pulses L {:.0} R {:.0} us",
                s.steps,
                h.rejected_samples,
                h.rejected_references,
                h.failsafe_entries,
                if h.in_failsafe { " (IN FAILSAFE: wings parked)" } else { "" },
                s.servo_errors,
                s.max_step_us,
                period_us,
                s.pulses.left_us,
                s.pulses.right_us
            );
        }
    }
}

/// A start-up step's value, or its error reported and the CPU parked (a configured servo keeps
/// its last pulse). Start-up only: the interrupt path never halts.
fn or_halt<T, E: Debug>(result: Result<T, E>, what: &str) -> T {
    match result {
        Ok(value) => value,
        Err(e) => {
            println!("halted: {what}: {e:?}");
            loop {
                core::hint::spin_loop();
            }
        }
    }
}
