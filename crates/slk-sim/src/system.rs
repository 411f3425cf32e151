//! The paper's five distinct cart-pole systems (docs/plant.md).

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::physics::params::CartPoleParams;

/// One plant with its rule target: parameters and the position β it must hold.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct System {
    /// Number in the paper (1 is the reference); 0 for a user-defined plant.
    pub id: u8,
    /// Physical parameters.
    pub params: CartPoleParams,
    /// Rule target β (m): the cart must stay near this position.
    pub beta: f64,
}

/// Table of docs/plant.md: (pole mass, cart mass, length, β).
const PAPER: [(f64, f64, f64, f64); 5] = [
    (1.0, 5.0, 0.2, 0.0),
    (3.0, 15.0, 0.6, 2.0),
    (4.0, 20.0, 0.8, 3.0),
    (5.0, 25.0, 1.0, 4.0),
    (6.0, 30.0, 1.2, 5.0),
];

impl System {
    /// Number of systems in the paper.
    pub const COUNT: u8 = 5;

    /// System `id` (1..=5) of the paper.
    pub fn paper(id: u8) -> Result<System> {
        let &(m, mc, l, beta) = PAPER.get(usize::from(id).wrapping_sub(1)).ok_or(Error::UnknownSystem(id))?;
        Ok(System { id, params: CartPoleParams::new(m, mc, l)?, beta })
    }

    /// All five systems of the paper, reference first.
    pub fn paper_all() -> Vec<System> {
        (1..=Self::COUNT).map(|i| Self::paper(i).expect("the paper's table is valid")).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_and_unknown_ids() {
        let all = System::paper_all();
        assert_eq!(all.len(), 5);
        assert_eq!(all[0].params.length(), 0.2);
        assert_eq!(all[4].params.cart_mass(), 30.0);
        assert_eq!(all[3].beta, 4.0);
        assert_eq!(System::paper(0), Err(Error::UnknownSystem(0)));
        assert_eq!(System::paper(6), Err(Error::UnknownSystem(6)));
    }
}
