//! Angle helpers shared by the flight stack.

use core::f32::consts::PI;

/// Degrees per radian.
pub const DEG_PER_RAD: f32 = 180.0 / PI;

/// Wraps an angle in degrees to `[-180, 180)`.
pub fn wrap_deg(angle_deg: f32) -> f32 {
    let wrapped = libm::fmodf(angle_deg + 180.0, 360.0);
    let wrapped = if wrapped < 0.0 { wrapped + 360.0 } else { wrapped };
    // fmodf can return exactly 360.0 after the correction for tiny negative inputs.
    if wrapped >= 360.0 { -180.0 } else { wrapped - 180.0 }
}

/// Wraps an angle in radians to `[0, 2π)`.
pub fn wrap_phase_rad(phase_rad: f32) -> f32 {
    let two_pi = 2.0 * PI;
    let wrapped = libm::fmodf(phase_rad, two_pi);
    let wrapped = if wrapped < 0.0 { wrapped + two_pi } else { wrapped };
    if wrapped >= two_pi { 0.0 } else { wrapped }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrap_deg_maps_to_half_open_interval() {
        assert_eq!(wrap_deg(0.0), 0.0);
        assert_eq!(wrap_deg(180.0), -180.0);
        assert_eq!(wrap_deg(-180.0), -180.0);
        assert_eq!(wrap_deg(190.0), -170.0);
        assert_eq!(wrap_deg(-190.0), 170.0);
        assert_eq!(wrap_deg(720.0 + 45.0), 45.0);
        for angle_deg in [-1e-7_f32, 179.99, -540.0, 1e6] {
            let w = wrap_deg(angle_deg);
            assert!((-180.0..180.0).contains(&w), "{angle_deg} -> {w}");
        }
    }

    #[test]
    fn wrap_phase_stays_in_range() {
        assert_eq!(wrap_phase_rad(0.0), 0.0);
        assert!((wrap_phase_rad(-0.5) - (2.0 * PI - 0.5)).abs() < 1e-6);
        assert!((wrap_phase_rad(7.0) - (7.0 - 2.0 * PI)).abs() < 1e-6);
    }
}
