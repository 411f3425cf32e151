//! The cart-pole itself: its parameters, equations of motion, the RK4 integrator and the
//! sampled plant with input saturation and process noise (docs/plant.md).

pub mod dynamics;
pub mod params;
pub mod plant;
pub mod rk4;
pub mod trig;
