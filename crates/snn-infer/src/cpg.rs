//! Central pattern generator: one sinusoidal stroke oscillator shared by both wings.
//!
//! `ζ(t) = A·sin(φ(t)) + o` per wing, with the phase `φ` advanced by `2π·f·dt` each control
//! step. Pitch is commanded by the same offset on both wings, yaw by opposite offsets, so a
//! pair of offsets `(pitch, yaw)` maps to `o_L = pitch + yaw`, `o_R = pitch − yaw`.

use core::f32::consts::PI;

use crate::angle::wrap_phase_rad;

/// Oscillator settings.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Deserialize, serde::Serialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct CpgConfig {
    /// Stroke amplitude A, degrees. Zero parks the wings (no flapping).
    pub amplitude_deg: f32,
    /// Flapping frequency f (the robot flies at ≈ 3.25 Hz).
    pub frequency_hz: f32,
    /// Phase φ at start-up, radians.
    pub initial_phase_rad: f32,
}

impl CpgConfig {
    /// Builds the oscillator for a control loop of period `sample_period_s`.
    pub fn init(&self, sample_period_s: f32) -> Cpg {
        Cpg {
            amplitude_deg: self.amplitude_deg,
            phase_rad: wrap_phase_rad(self.initial_phase_rad),
            phase_step_rad: 2.0 * PI * self.frequency_hz * sample_period_s,
        }
    }
}

/// Offsets commanded by the controllers, degrees.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Offsets {
    /// Symmetric offset (pitch control).
    pub pitch_deg: f32,
    /// Differential offset (yaw control).
    pub yaw_deg: f32,
}

/// Commanded stroke angles of the two wings, degrees.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Strokes {
    /// Left wing stroke angle, deg.
    pub left_deg: f32,
    /// Right wing stroke angle, deg.
    pub right_deg: f32,
}

/// Oscillator state: amplitude (deg), phase (rad) and the phase advance per control step
/// (rad). Built by [`CpgConfig::init`].
///
/// ```rust
/// use core::f32::consts::PI;
/// use snn_infer::cpg::{CpgConfig, Offsets};
///
/// // 2.5 Hz at 100 Hz: a quarter wingbeat is 10 steps.
/// let mut cpg = CpgConfig { amplitude_deg: 60.0, frequency_hz: 2.5, initial_phase_rad: 0.0 }.init(0.01);
/// let offsets = Offsets { pitch_deg: 4.0, yaw_deg: 1.0 };
/// // At φ = 0 the strokes are the offsets: left = pitch + yaw, right = pitch − yaw.
/// let s = cpg.step(offsets).unwrap();
/// assert_eq!((s.left_deg, s.right_deg), (5.0, 3.0));
/// cpg.advance(9);
/// assert!((cpg.phase_rad() - PI / 2.0).abs() < 1e-5);
/// // At φ = π/2 the oscillation is at its full amplitude: 60 + 5 and 60 + 3.
/// let s = cpg.strokes(offsets).unwrap();
/// assert!((s.left_deg - 65.0).abs() < 1e-3 && (s.right_deg - 63.0).abs() < 1e-3);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cpg {
    amplitude_deg: f32,
    phase_rad: f32,
    phase_step_rad: f32,
}

impl Cpg {
    /// Stroke angles at the current phase with these offsets; then advances the phase one
    /// step. Returns `None` while the wings are parked (amplitude zero).
    pub fn step(&mut self, offsets: Offsets) -> Option<Strokes> {
        let strokes = self.strokes(offsets);
        self.advance(1);
        strokes
    }

    /// Stroke angles at the current phase, without advancing.
    pub fn strokes(&self, offsets: Offsets) -> Option<Strokes> {
        if self.amplitude_deg == 0.0 {
            return None;
        }
        let oscillation = self.amplitude_deg * libm::sinf(self.phase_rad);
        Some(Strokes {
            left_deg: oscillation + offsets.pitch_deg + offsets.yaw_deg,
            right_deg: oscillation + offsets.pitch_deg - offsets.yaw_deg,
        })
    }

    /// Advances the phase by `steps` control periods (used across gaps in a replayed log).
    pub fn advance(&mut self, steps: u32) {
        self.phase_rad = wrap_phase_rad(self.phase_rad + self.phase_step_rad * steps as f32);
    }

    /// Current phase in `[0, 2π)`.
    pub fn phase_rad(&self) -> f32 {
        self.phase_rad
    }

    /// Sets phase and amplitude (replaying a log that recorded them).
    pub fn set_state(&mut self, phase_rad: f32, amplitude_deg: f32) {
        self.phase_rad = wrap_phase_rad(phase_rad);
        self.amplitude_deg = amplitude_deg;
    }

    /// Changes the frequency (and amplitude) from this step on, keeping the phase.
    pub fn retune(&mut self, frequency_hz: f32, amplitude_deg: f32, sample_period_s: f32) {
        self.phase_step_rad = 2.0 * PI * frequency_hz * sample_period_s;
        self.amplitude_deg = amplitude_deg;
    }

    /// Current amplitude, degrees.
    pub fn amplitude_deg(&self) -> f32 {
        self.amplitude_deg
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config() -> CpgConfig {
        CpgConfig { amplitude_deg: 64.4, frequency_hz: 3.25, initial_phase_rad: 0.0 }
    }

    #[test]
    fn pitch_and_yaw_modes() {
        let mut cpg = config().init(0.01);
        cpg.set_state(PI / 2.0, 64.4);
        let pitch = cpg.strokes(Offsets { pitch_deg: 5.0, yaw_deg: 0.0 }).unwrap();
        assert_eq!((pitch.left_deg, pitch.right_deg), (69.4, 69.4));
        let yaw = cpg.strokes(Offsets { pitch_deg: 0.0, yaw_deg: 3.0 }).unwrap();
        assert_eq!((yaw.left_deg, yaw.right_deg), (67.4, 61.4));
    }

    #[test]
    fn one_period_returns_to_the_start() {
        // 3.25 Hz at 100 Hz: 400 steps are exactly 13 wingbeats.
        let mut cpg = CpgConfig { initial_phase_rad: 0.3, ..config() }.init(0.01);
        let first = cpg.step(Offsets::default()).unwrap();
        cpg.advance(399);
        let again = cpg.step(Offsets::default()).unwrap();
        assert!((first.left_deg - again.left_deg).abs() < 1e-3);
        // Over a period the mean stroke is the offset.
        let mut sum = 0.0;
        for _ in 0..400 {
            sum += cpg.step(Offsets { pitch_deg: 2.0, yaw_deg: 0.0 }).unwrap().left_deg;
        }
        assert!((sum / 400.0 - 2.0).abs() < 1e-3);
    }

    #[test]
    fn parked_wings_give_no_strokes() {
        let mut cpg = CpgConfig { amplitude_deg: 0.0, ..config() }.init(0.01);
        assert_eq!(cpg.step(Offsets { pitch_deg: 4.0, yaw_deg: 0.0 }), None);
    }
}
