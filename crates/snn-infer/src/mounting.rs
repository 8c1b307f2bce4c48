//! How the flight controller is mounted in the body.
//!
//! The project's logs hold IMU vectors in body axes (x: roll axis, y: pitch axis, z: yaw
//! axis). The robot's flight controller is mounted rotated, and its Madgwick filter runs in
//! the flight-controller (FC) frame; the onboard stack then labels the FC-frame Euler angles
//! by the body axes they turn about (on AirPulse, FC roll is the body pitch). [`Mounting`]
//! carries that signed axis permutation so that vectors and angles cross between the two
//! frames exactly as onboard.

/// One of the three axes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Axis {
    /// The x axis (index 0).
    X = 0,
    /// The y axis (index 1).
    Y = 1,
    /// The z axis (index 2).
    Z = 2,
}

/// An axis with a sign, written `"+x"`, `"-y"`, … in configs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SignedAxis {
    /// Which axis.
    pub axis: Axis,
    /// Whether it points the opposite way (`"-"`).
    pub negated: bool,
}

impl SignedAxis {
    fn sign(self) -> f32 {
        if self.negated { -1.0 } else { 1.0 }
    }
}

/// A config string that is not one of `+x -x +y -y +z -z`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct InvalidAxis;

impl core::fmt::Display for InvalidAxis {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("expected one of \"+x\", \"-x\", \"+y\", \"-y\", \"+z\", \"-z\"")
    }
}

impl TryFrom<&str> for SignedAxis {
    type Error = InvalidAxis;
    fn try_from(text: &str) -> Result<Self, InvalidAxis> {
        let (negated, name) = match text.as_bytes() {
            [b'+', name] => (false, *name),
            [b'-', name] => (true, *name),
            [name] => (false, *name),
            _ => return Err(InvalidAxis),
        };
        let axis = match name.to_ascii_lowercase() {
            b'x' => Axis::X,
            b'y' => Axis::Y,
            b'z' => Axis::Z,
            _ => return Err(InvalidAxis),
        };
        Ok(SignedAxis { axis, negated })
    }
}

#[cfg(feature = "serde")]
impl<'de> serde::Deserialize<'de> for SignedAxis {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct Visitor;
        impl serde::de::Visitor<'_> for Visitor {
            type Value = SignedAxis;
            fn expecting(&self, f: &mut core::fmt::Formatter) -> core::fmt::Result {
                core::fmt::Display::fmt(&InvalidAxis, f)
            }
            fn visit_str<E: serde::de::Error>(self, text: &str) -> Result<SignedAxis, E> {
                SignedAxis::try_from(text).map_err(|_| E::invalid_value(serde::de::Unexpected::Str(text), &self))
            }
        }
        deserializer.deserialize_str(Visitor)
    }
}

#[cfg(feature = "serde")]
impl serde::Serialize for SignedAxis {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.serialize_str((*self).into())
    }
}

impl From<SignedAxis> for &'static str {
    fn from(a: SignedAxis) -> &'static str {
        const NAMES: [[&str; 3]; 2] = [["+x", "+y", "+z"], ["-x", "-y", "-z"]];
        NAMES[a.negated as usize][a.axis as usize]
    }
}

/// Why a mounting was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InvalidMounting {
    /// Two body axes name the same flight-controller axis.
    NotAPermutation,
    /// The permutation mirrors the frame (determinant −1); a mounting is a rotation.
    Mirrored,
}

impl core::fmt::Display for InvalidMounting {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            InvalidMounting::NotAPermutation => "each flight-controller axis must appear exactly once",
            InvalidMounting::Mirrored => "the axes describe a mirror image, not a rotation",
        })
    }
}

/// Body axes in terms of flight-controller axes: body component `i` equals
/// `body_from_fc[i]` of the FC vector (AirPulse: `["-y", "+x", "+z"]`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Deserialize, serde::Serialize))]
#[cfg_attr(feature = "serde", serde(try_from = "[SignedAxis; 3]", into = "[SignedAxis; 3]"))]
pub struct Mounting {
    body_from_fc: [SignedAxis; 3],
}

impl Mounting {
    /// Body and FC frames coincide.
    pub const IDENTITY: Mounting = Mounting {
        body_from_fc: [
            SignedAxis { axis: Axis::X, negated: false },
            SignedAxis { axis: Axis::Y, negated: false },
            SignedAxis { axis: Axis::Z, negated: false },
        ],
    };

    /// Checks that the axes form a rotation.
    pub fn new(body_from_fc: [SignedAxis; 3]) -> Result<Mounting, InvalidMounting> {
        let [a, b, c] = body_from_fc.map(|s| s.axis as usize);
        if a == b || b == c || a == c {
            return Err(InvalidMounting::NotAPermutation);
        }
        // Sign of the permutation times the product of the axis signs.
        let even = matches!((a, b, c), (0, 1, 2) | (1, 2, 0) | (2, 0, 1));
        let flips = body_from_fc.iter().filter(|s| s.negated).count();
        if even != (flips % 2 == 0) {
            return Err(InvalidMounting::Mirrored);
        }
        Ok(Mounting { body_from_fc })
    }

    /// The axes as configured.
    pub fn axes(&self) -> [SignedAxis; 3] {
        self.body_from_fc
    }

    /// Body-frame vector of an FC-frame vector.
    pub fn body_from_fc(&self, fc: [f32; 3]) -> [f32; 3] {
        self.body_from_fc.map(|s| s.sign() * fc[s.axis as usize])
    }

    /// FC-frame vector of a body-frame vector.
    pub fn fc_from_body(&self, body: [f32; 3]) -> [f32; 3] {
        let mut fc = [0.0; 3];
        for (s, value) in self.body_from_fc.iter().zip(body) {
            fc[s.axis as usize] = s.sign() * value;
        }
        fc
    }

    /// The onboard labelling of FC-frame ZYX Euler angles `[roll, pitch, yaw]` by body
    /// axes: each body angle is the FC angle about the FC axis that body axis maps to.
    /// (This is a relabelling, not a change of frame: it is what the robot's stack does.)
    pub fn body_euler_from_fc(&self, fc_euler_deg: [f32; 3]) -> [f32; 3] {
        self.body_from_fc(fc_euler_deg)
    }

    /// Inverse of [`Mounting::body_euler_from_fc`].
    pub fn fc_euler_from_body(&self, body_euler_deg: [f32; 3]) -> [f32; 3] {
        self.fc_from_body(body_euler_deg)
    }
}

impl TryFrom<[SignedAxis; 3]> for Mounting {
    type Error = InvalidMounting;
    fn try_from(axes: [SignedAxis; 3]) -> Result<Self, InvalidMounting> {
        Mounting::new(axes)
    }
}

impl From<Mounting> for [SignedAxis; 3] {
    fn from(m: Mounting) -> [SignedAxis; 3] {
        m.body_from_fc
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn axes(names: [&str; 3]) -> [SignedAxis; 3] {
        names.map(|n| SignedAxis::try_from(n).unwrap())
    }

    #[test]
    fn airpulse_mounting_maps_axes_and_angles() {
        let m = Mounting::new(axes(["-y", "+x", "+z"])).unwrap();
        // Sensor (wx, wy, wz) = (1, 2, 3) → body (−wy, wx, wz).
        assert_eq!(m.body_from_fc([1.0, 2.0, 3.0]), [-2.0, 1.0, 3.0]);
        assert_eq!(m.fc_from_body([-2.0, 1.0, 3.0]), [1.0, 2.0, 3.0]);
        // roll_6 = 10 (body pitch), pitch_6 = 4 (minus body roll), yaw_6 = 30.
        assert_eq!(m.body_euler_from_fc([10.0, 4.0, 30.0]), [-4.0, 10.0, 30.0]);
        assert_eq!(m.fc_euler_from_body([-4.0, 10.0, 30.0]), [10.0, 4.0, 30.0]);
    }

    #[test]
    fn refuses_non_rotations() {
        assert_eq!(Mounting::new(axes(["+x", "+x", "+z"])), Err(InvalidMounting::NotAPermutation));
        assert_eq!(Mounting::new(axes(["+y", "+x", "+z"])), Err(InvalidMounting::Mirrored));
        assert_eq!(Mounting::new(axes(["-x", "+y", "+z"])), Err(InvalidMounting::Mirrored));
        assert!(Mounting::new(axes(["-x", "-y", "+z"])).is_ok());
        assert!(SignedAxis::try_from("+w").is_err());
        assert!(SignedAxis::try_from("x+").is_err());
    }
}
