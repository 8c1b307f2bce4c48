//! Wing commands → servo pulses: the one actuation path of the robot. Firmware, the
//! baseline stack and the simulator's closed loop all turn commands into pulses here.
//!
//! - CPG offsets: the CPG makes the stroke angles (`A·sin φ + o`), the servos map them to
//!   pulses ([`ServoPair::pulses`]: trim, stroke steps, limits).
//! - Direct pulses (CPG-agnostic controllers): clamped to each servo's limits; a non-finite
//!   pulse parks that servo at its centre. The CPG's phase still advances, so that a switch
//!   back to offsets finds the rhythm where it would be.
//! - While the CPG's amplitude is zero the wings are parked, whatever the command.
//! - [`Actuator::park`]: parked on purpose (the failsafe).

use crate::cpg::{Cpg, Strokes};
use crate::flight::Command;
use crate::pwm::{Pulses, ServoPair};

/// What the wings were given in one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Actuation {
    /// CPG phase at which this step's strokes were made, rad.
    pub cpg_phase_rad: f32,
    /// The strokes the servos make; `None` while the wings are parked.
    pub strokes: Option<Strokes>,
    /// Within the servo limits, always finite.
    pub pulses: Pulses,
}

/// CPG and servos: turns each step's [`Command`] into an [`Actuation`] (see the module
/// docs for the rules).
///
/// ```rust
/// use snn_infer::actuation::Actuator;
/// use snn_infer::cpg::{CpgConfig, Offsets};
/// use snn_infer::flight::Command;
/// use snn_infer::pwm::{ServoConfig, ServoPair};
///
/// let left = ServoConfig {
///     center_us: 1500.0,
///     us_per_deg: 10.0,
///     trim_deg: 0.0,
///     stroke_step_deg: 0.0,
///     min_us: 1000.0,
///     max_us: 2000.0,
/// };
/// // The right servo is mirrored.
/// let servos = ServoPair { left, right: ServoConfig { us_per_deg: -10.0, ..left } };
/// // Phase 0: sin φ = 0, so the strokes are the offsets alone.
/// let cpg = CpgConfig { amplitude_deg: 60.0, frequency_hz: 3.25, initial_phase_rad: 0.0 }.init(0.01);
/// let mut actuator = Actuator::new(cpg, servos);
/// let out = actuator.actuate(&Command::Offsets(Offsets { pitch_deg: 5.0, yaw_deg: 0.0 }));
/// // 1500 + 10·5 on the left, 1500 − 10·5 on the mirrored right.
/// assert_eq!((out.pulses.left_us, out.pulses.right_us), (1550.0, 1450.0));
/// assert_eq!(out.cpg_phase_rad, 0.0);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Actuator {
    cpg: Cpg,
    servos: ServoPair,
}

impl Actuator {
    /// An actuator driving `servos` with the rhythm of `cpg` (phase and amplitude as `cpg`
    /// holds them now).
    pub fn new(cpg: Cpg, servos: ServoPair) -> Self {
        Actuator { cpg, servos }
    }

    /// One step of `command`.
    pub fn actuate(&mut self, command: &Command) -> Actuation {
        let cpg_phase_rad = self.cpg.phase_rad();
        match command {
            Command::Offsets(offsets) => {
                let strokes = self.cpg.step(*offsets);
                Actuation { cpg_phase_rad, strokes, pulses: self.servos.pulses(strokes) }
            }
            Command::Pulses(_) if self.cpg.amplitude_deg() == 0.0 => self.park(),
            Command::Pulses(pulses) => {
                self.cpg.advance(1);
                let (left, right) = (&self.servos.left, &self.servos.right);
                let pulses = Pulses {
                    left_us: left.limit_pulse_us(pulses.left_us),
                    right_us: right.limit_pulse_us(pulses.right_us),
                };
                let strokes =
                    Strokes { left_deg: left.stroke_deg(pulses.left_us), right_deg: right.stroke_deg(pulses.right_us) };
                Actuation { cpg_phase_rad, strokes: Some(strokes), pulses }
            }
        }
    }

    /// One step with the wings parked at their centres; the CPG's phase advances.
    pub fn park(&mut self) -> Actuation {
        let cpg_phase_rad = self.cpg.phase_rad();
        self.cpg.advance(1);
        Actuation { cpg_phase_rad, strokes: None, pulses: self.servos.pulses(None) }
    }

    /// The oscillator.
    pub fn cpg(&self) -> &Cpg {
        &self.cpg
    }

    /// The oscillator, to replay a log's phase or change the flapping frequency.
    pub fn cpg_mut(&mut self) -> &mut Cpg {
        &mut self.cpg
    }

    /// The servo calibration the pulses are computed with.
    pub fn servos(&self) -> &ServoPair {
        &self.servos
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cpg::{CpgConfig, Offsets};
    use crate::pwm::ServoConfig;

    fn actuator(amplitude_deg: f32) -> Actuator {
        let left = ServoConfig {
            center_us: 1400.0,
            us_per_deg: 11.0,
            trim_deg: 3.0,
            stroke_step_deg: 1.0,
            min_us: 500.0,
            max_us: 2500.0,
        };
        let servos = ServoPair { left, right: ServoConfig { center_us: 1600.0, us_per_deg: -11.0, ..left } };
        let cpg = CpgConfig { amplitude_deg, frequency_hz: 3.25, initial_phase_rad: 0.0 }.init(0.01);
        Actuator::new(cpg, servos)
    }

    #[test]
    fn direct_pulses_are_limited_and_non_finite_ones_park_the_servo() {
        let mut a = actuator(64.4);
        let out = a.actuate(&Command::Pulses(Pulses { left_us: 9000.0, right_us: f32::NAN }));
        assert_eq!((out.pulses.left_us, out.pulses.right_us), (2500.0, 1600.0));
        // The strokes are those of the applied pulses: (2500 − 1400)/11 − 3 = 97.
        let strokes = out.strokes.unwrap();
        assert!((strokes.left_deg - 97.0).abs() < 1e-4 && (strokes.right_deg + 3.0).abs() < 1e-4);
        let out = a.actuate(&Command::Pulses(Pulses { left_us: -1e30, right_us: f32::INFINITY }));
        assert_eq!((out.pulses.left_us, out.pulses.right_us), (500.0, 1600.0));
        // The CPG kept its rhythm: two steps of 2π·3.25·0.01.
        assert!((a.cpg().phase_rad() - 2.0 * 2.0 * core::f32::consts::PI * 0.0325).abs() < 1e-5);
    }

    #[test]
    fn zero_amplitude_and_park_centre_the_servos() {
        let mut a = actuator(0.0);
        for command in
            [Command::Pulses(Pulses { left_us: 2000.0, right_us: 1000.0 }), Command::Offsets(Offsets::default())]
        {
            let out = a.actuate(&command);
            assert_eq!((out.pulses.left_us, out.pulses.right_us, out.strokes), (1400.0, 1600.0, None));
        }
        let mut a = actuator(64.4);
        let out = a.park();
        assert_eq!((out.pulses.left_us, out.pulses.right_us, out.strokes), (1400.0, 1600.0, None));
    }

    #[test]
    fn offsets_go_through_the_cpg_and_servos() {
        let mut a = actuator(64.4);
        let mut cpg = *a.cpg();
        let offsets = Offsets { pitch_deg: 4.0, yaw_deg: -2.0 };
        for _ in 0..50 {
            let out = a.actuate(&Command::Offsets(offsets));
            let strokes = cpg.step(offsets);
            assert_eq!((out.strokes, out.pulses), (strokes, a.servos().pulses(strokes)));
        }
    }
}
