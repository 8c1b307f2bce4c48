//! Units a recorded log may use, and their conversion to the canonical units.

use serde::Deserialize;

/// A unit named in an import mapping.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
pub enum Unit {
    #[serde(rename = "dps")]
    DegPerS,
    #[serde(rename = "rad_s")]
    RadPerS,
    #[serde(rename = "g")]
    G,
    #[serde(rename = "m_s2")]
    MeterPerS2,
    #[serde(rename = "deg")]
    Deg,
    #[serde(rename = "rad")]
    Rad,
    #[serde(rename = "us")]
    Microsecond,
    #[serde(rename = "ms")]
    Millisecond,
    #[serde(rename = "s")]
    Second,
}

/// What a unit measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Quantity {
    AngularRate,
    Acceleration,
    Angle,
    Duration,
}

/// Standard gravity, m/s².
pub const STANDARD_GRAVITY: f64 = 9.80665;

impl Unit {
    pub fn quantity(self) -> Quantity {
        match self {
            Unit::DegPerS | Unit::RadPerS => Quantity::AngularRate,
            Unit::G | Unit::MeterPerS2 => Quantity::Acceleration,
            Unit::Deg | Unit::Rad => Quantity::Angle,
            Unit::Microsecond | Unit::Millisecond | Unit::Second => Quantity::Duration,
        }
    }

    /// Factor to `canonical`, which must measure the same quantity.
    pub fn factor_to(self, canonical: Unit) -> Option<f64> {
        (self.quantity() == canonical.quantity()).then(|| self.in_si() / canonical.in_si())
    }

    fn in_si(self) -> f64 {
        match self {
            Unit::DegPerS | Unit::Deg => std::f64::consts::PI / 180.0,
            Unit::RadPerS | Unit::Rad | Unit::Second => 1.0,
            Unit::G => STANDARD_GRAVITY,
            Unit::MeterPerS2 => 1.0,
            Unit::Microsecond => 1e-6,
            Unit::Millisecond => 1e-3,
        }
    }

    /// The unit a canonical column name ends in.
    pub fn of_column(name: &str) -> Option<Unit> {
        let suffixes = [
            ("_dps", Unit::DegPerS),
            ("_g", Unit::G),
            ("_deg", Unit::Deg),
            ("_rad", Unit::Rad),
            ("_us", Unit::Microsecond),
        ];
        suffixes.iter().find(|(suffix, _)| name.ends_with(suffix)).map(|(_, unit)| *unit)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn conversions() {
        assert!((Unit::RadPerS.factor_to(Unit::DegPerS).unwrap() - 57.29577951308232).abs() < 1e-12);
        assert!((Unit::MeterPerS2.factor_to(Unit::G).unwrap() * 9.80665 - 1.0).abs() < 1e-12);
        assert_eq!(Unit::Millisecond.factor_to(Unit::Second), Some(1e-3));
        assert_eq!(Unit::Deg.factor_to(Unit::G), None);
        assert_eq!(Unit::of_column("gyro_x_dps"), Some(Unit::DegPerS));
        assert_eq!(Unit::of_column("pwm_left_us"), Some(Unit::Microsecond));
    }
}
