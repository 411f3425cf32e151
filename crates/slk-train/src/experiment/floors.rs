//! Work a run does once per (system, SNR, seed) rather than once per unit: the DMDc fit and
//! its closed loops (the full-state floor, with the reference scores they carry). None of it
//! depends on a unit's latent width or L5 weight, so the units of one (system, SNR, seed) share
//! it; a unit computed alone (`run_unit` without a cache, as a Ray task does) gets the same bits.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use crate::error::Result;
use crate::eval::{ControlSummary, Dmdc};

/// Which floor: system id, SNR (its bits), seed.
type Key = (u8, u64, u64);

/// The DMDc model of one system's data and its closed loops, one per control variant in order,
/// the first variant's first episode recorded (a unit that does not record drops it).
#[derive(Debug)]
pub(super) struct Floor {
    pub(super) dmdc: Dmdc,
    pub(super) control: Vec<ControlSummary>,
}

/// One floor's place: empty until a unit has computed it; its lock makes the others wait.
type Slot = Arc<Mutex<Option<Arc<Floor>>>>;

/// The floors of a run, each computed by the first unit that needs it.
#[derive(Debug, Default)]
pub struct FloorCache {
    slots: Mutex<HashMap<Key, Slot>>,
}

impl FloorCache {
    /// The floor of `key`, computed with `make` the first time (other units needing it wait);
    /// an error is returned and nothing kept, so a later unit tries again.
    pub(super) fn get(
        &self,
        system: u8,
        snr_db: f64,
        seed: u64,
        make: impl FnOnce() -> Result<Floor>,
    ) -> Result<Arc<Floor>> {
        let key = (system, snr_db.to_bits(), seed);
        let slot = Arc::clone(self.slots.lock().expect("no worker panics").entry(key).or_default());
        let mut value = slot.lock().expect("no worker panics");
        if let Some(f) = value.as_ref() {
            return Ok(Arc::clone(f));
        }
        let f = Arc::new(make()?);
        *value = Some(Arc::clone(&f));
        Ok(f)
    }

    /// Floors computed so far.
    pub fn len(&self) -> usize {
        let slots = self.slots.lock().expect("no worker panics");
        slots.values().filter(|s| s.lock().expect("no worker panics").is_some()).count()
    }

    /// Whether none is computed yet.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}
