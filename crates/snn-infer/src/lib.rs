//! Everything that runs onboard the flapping-wing robot, `no_std`, no allocation.
//!
//! The baseline flight stack that flew the real robot lives here so that one implementation
//! serves offline replay (in `datagen`) and firmware (as the fallback controller):
//!
//! IMU (body axes) → [`mounting`] → [`madgwick`] (flight-controller frame) → Euler angles in
//! body labels → [`rls`] (slow mean of the undulating attitude) → [`pid`] per channel →
//! [`cpg`] stroke angles → [`pwm`] servo pulse widths ([`actuation`] is the one path from a
//! command to the pulses). [`stack::BaselineStack`] wires them together with the onboard
//! timing; [`gyro_bias`] estimates the start-up gyro bias that the firmware subtracts before
//! any of it runs.
//!
//! The learned replacement: an [`artifact`] (networks plus the [`onboard`] configuration)
//! run by the [`runtime`]s (in `f32`, or in integers: [`fixed`]) inside the [`cascade`], behind the input checks and failsafe of
//! [`failsafe`]; [`profile`] measures its cost.
#![no_std]
#![forbid(unsafe_code)]
#![warn(missing_docs)]

#[cfg(feature = "alloc")]
extern crate alloc;

pub mod actuation;
pub mod angle;
pub mod artifact;
pub mod cascade;
pub mod channel;
pub mod cpg;
pub mod failsafe;
pub mod fixed;
pub mod flight;
pub mod gyro_bias;
pub mod heading;
pub mod madgwick;
pub mod mounting;
pub mod onboard;
pub mod pid;
pub mod profile;
pub mod pwm;
pub mod rls;
pub mod runtime;
pub mod stack;
pub mod yaw;
