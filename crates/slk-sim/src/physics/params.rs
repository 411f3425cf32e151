//! Physical parameters of one cart-pole, validated on construction.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result, non_negative, positive};

/// Standard gravity (m/s²), docs/plant.md.
pub const GRAVITY: f64 = 9.81;

/// Physical parameters of a cart-pole with a point-mass pole; always valid once built.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "CartPoleParamsSpec", into = "CartPoleParamsSpec")]
pub struct CartPoleParams {
    pole_mass: f64,
    cart_mass: f64,
    length: f64,
    gravity: f64,
    cart_friction: f64,
    pivot_friction: f64,
}

/// The serialised form of [`CartPoleParams`]; checked by `TryFrom` when read.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CartPoleParamsSpec {
    /// Pole (point) mass m in kg, > 0.
    pub pole_mass: f64,
    /// Cart mass M in kg, > 0.
    pub cart_mass: f64,
    /// Pivot-to-mass distance l in m, > 0.
    pub length: f64,
    /// Gravity g in m/s², > 0 (default 9.81).
    #[serde(default = "default_gravity")]
    pub gravity: f64,
    /// Viscous cart friction b_c in N·s/m, >= 0 (default 0).
    #[serde(default)]
    pub cart_friction: f64,
    /// Viscous pivot friction b_p in N·m·s/rad, >= 0 (default 0).
    #[serde(default)]
    pub pivot_friction: f64,
}

fn default_gravity() -> f64 {
    GRAVITY
}

impl TryFrom<CartPoleParamsSpec> for CartPoleParams {
    type Error = Error;
    fn try_from(s: CartPoleParamsSpec) -> Result<Self> {
        Ok(CartPoleParams {
            pole_mass: positive("pole_mass", s.pole_mass)?,
            cart_mass: positive("cart_mass", s.cart_mass)?,
            length: positive("length", s.length)?,
            gravity: positive("gravity", s.gravity)?,
            cart_friction: non_negative("cart_friction", s.cart_friction)?,
            pivot_friction: non_negative("pivot_friction", s.pivot_friction)?,
        })
    }
}

impl From<CartPoleParams> for CartPoleParamsSpec {
    fn from(p: CartPoleParams) -> Self {
        CartPoleParamsSpec {
            pole_mass: p.pole_mass,
            cart_mass: p.cart_mass,
            length: p.length,
            gravity: p.gravity,
            cart_friction: p.cart_friction,
            pivot_friction: p.pivot_friction,
        }
    }
}

impl CartPoleParams {
    /// Frictionless cart-pole with standard gravity; errors on non-positive or non-finite values.
    pub fn new(pole_mass: f64, cart_mass: f64, length: f64) -> Result<Self> {
        Self::try_from(CartPoleParamsSpec {
            pole_mass,
            cart_mass,
            length,
            gravity: GRAVITY,
            cart_friction: 0.0,
            pivot_friction: 0.0,
        })
    }

    /// The same plant with viscous cart (`b_c`) and pivot (`b_p`) friction.
    pub fn with_friction(self, cart_friction: f64, pivot_friction: f64) -> Result<Self> {
        let mut s = CartPoleParamsSpec::from(self);
        s.cart_friction = cart_friction;
        s.pivot_friction = pivot_friction;
        Self::try_from(s)
    }

    /// The same plant under another gravity.
    pub fn with_gravity(self, gravity: f64) -> Result<Self> {
        let mut s = CartPoleParamsSpec::from(self);
        s.gravity = gravity;
        Self::try_from(s)
    }

    /// Pole mass m (kg).
    pub fn pole_mass(&self) -> f64 {
        self.pole_mass
    }
    /// Cart mass M (kg).
    pub fn cart_mass(&self) -> f64 {
        self.cart_mass
    }
    /// Pole length l (m).
    pub fn length(&self) -> f64 {
        self.length
    }
    /// Gravity g (m/s²).
    pub fn gravity(&self) -> f64 {
        self.gravity
    }
    /// Cart viscous friction b_c.
    pub fn cart_friction(&self) -> f64 {
        self.cart_friction
    }
    /// Pivot viscous friction b_p.
    pub fn pivot_friction(&self) -> f64 {
        self.pivot_friction
    }
    /// Total mass M + m (kg).
    pub fn total_mass(&self) -> f64 {
        self.cart_mass + self.pole_mass
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rejects_bad_values_with_the_field_name() {
        let e = CartPoleParams::new(0.0, 5.0, 0.2).unwrap_err();
        assert!(matches!(e, Error::InvalidParam { field: "pole_mass", .. }), "{e}");
        let e = CartPoleParams::new(1.0, f64::NAN, 0.2).unwrap_err();
        assert!(matches!(e, Error::InvalidParam { field: "cart_mass", .. }));
        let e = CartPoleParams::new(1.0, 5.0, -0.2).unwrap_err();
        assert!(matches!(e, Error::InvalidParam { field: "length", .. }));
        let e = CartPoleParams::new(1.0, 5.0, f64::INFINITY).unwrap_err();
        assert!(matches!(e, Error::InvalidParam { field: "length", .. }));
        let p = CartPoleParams::new(1.0, 5.0, 0.2).unwrap();
        let e = p.with_friction(-1.0, 0.0).unwrap_err();
        assert!(matches!(e, Error::InvalidParam { field: "cart_friction", .. }));
        assert!(p.with_gravity(0.0).is_err());
    }

    #[test]
    fn json_round_trip_and_validation_on_read() {
        let p = CartPoleParams::new(3.0, 15.0, 0.6).unwrap().with_friction(0.1, 0.01).unwrap();
        let s = serde_json::to_string(&p).unwrap();
        let q: CartPoleParams = serde_json::from_str(&s).unwrap();
        assert_eq!(p, q);
        let bad = r#"{"pole_mass": -1, "cart_mass": 5, "length": 0.2}"#;
        let e = serde_json::from_str::<CartPoleParams>(bad).unwrap_err().to_string();
        assert!(e.contains("pole_mass"), "{e}");
        let unknown = r#"{"pole_mass": 1, "cart_mass": 5, "length": 0.2, "lenght": 1}"#;
        assert!(serde_json::from_str::<CartPoleParams>(unknown).is_err());
        let defaults: CartPoleParams =
            serde_json::from_str(r#"{"pole_mass": 1, "cart_mass": 5, "length": 0.2}"#).unwrap();
        assert_eq!(defaults.gravity(), GRAVITY);
        assert_eq!(defaults.cart_friction(), 0.0);
    }
}
