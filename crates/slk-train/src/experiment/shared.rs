//! Work a run does once per (system, SNR, seed) rather than once per unit: every system's data
//! sets and their trip over the link, the DMDc fit and its closed loops (the full-state floor,
//! with the reference scores they carry). None of it depends on a unit's latent width or L5
//! weight, so the units of one (SNR, seed) share it; a unit computed alone (`run_unit` without a
//! cache, as a Ray task does) gets the same bits.

use std::collections::HashMap;
use std::hash::Hash;
use std::sync::{Arc, Mutex};

use crate::error::Result;
use crate::experiment::grid::Unit;
use crate::experiment::unit::SystemData;
use slk_loop::{ControlSummary, Dmdc};

/// Which floor: system id, SNR (its bits), seed.
type FloorKey = (u8, u64, u64);
/// Which data sets: SNR (its bits), seed.
type DataKey = (u64, u64);

fn data_key(unit: &Unit) -> DataKey {
    (unit.snr_db.to_bits(), unit.seed)
}

/// The DMDc model of one system's data and its closed loops, one per control variant in order,
/// the first variant's first episode recorded (a unit that does not record drops it).
#[derive(Debug)]
pub(super) struct Floor {
    pub(super) dmdc: Dmdc,
    pub(super) control: Vec<ControlSummary>,
}

/// One value's place: empty until a caller has computed it; its lock makes the others wait.
type Slot<V> = Arc<Mutex<Option<Arc<V>>>>;

/// Values computed once each, by the first caller that needs one (the others wait for it).
#[derive(Debug)]
struct OnceMap<K, V> {
    slots: Mutex<HashMap<K, Slot<V>>>,
}

impl<K, V> Default for OnceMap<K, V> {
    fn default() -> Self {
        OnceMap { slots: Mutex::new(HashMap::new()) }
    }
}

impl<K: Eq + Hash + Copy, V> OnceMap<K, V> {
    /// The value of `key`, computed with `make` the first time; an error is returned and
    /// nothing kept, so a later caller tries again.
    fn get(&self, key: K, make: impl FnOnce() -> Result<V>) -> Result<Arc<V>> {
        let slot = Arc::clone(self.slots.lock().expect("no worker panics").entry(key).or_default());
        let mut value = slot.lock().expect("no worker panics");
        if let Some(v) = value.as_ref() {
            return Ok(Arc::clone(v));
        }
        let v = Arc::new(make()?);
        *value = Some(Arc::clone(&v));
        Ok(v)
    }

    /// Drops the value of `key` (a later caller computes it again).
    fn forget(&self, key: &K) {
        self.slots.lock().expect("no worker panics").remove(key);
    }

    /// Values computed so far and still kept.
    fn len(&self) -> usize {
        let slots = self.slots.lock().expect("no worker panics");
        slots.values().filter(|s| s.lock().expect("no worker panics").is_some()).count()
    }
}

/// What the units of a run share, each part computed by the first unit that needs it.
#[derive(Debug, Default)]
pub struct RunCache {
    floors: OnceMap<FloorKey, Floor>,
    data: OnceMap<DataKey, Vec<SystemData>>,
    /// Units still to take each (SNR, seed)'s data sets; at zero the cache lets them go. A key
    /// not counted keeps its data sets until the cache is dropped.
    data_uses: Mutex<HashMap<DataKey, usize>>,
    data_made: Mutex<usize>,
}

impl RunCache {
    /// A cache for the units of `grid`: each (SNR, seed)'s data sets are dropped once every
    /// unit of the grid with that key has taken them.
    pub fn for_grid(grid: &[Unit]) -> RunCache {
        let mut uses = HashMap::new();
        for u in grid {
            *uses.entry(data_key(u)).or_insert(0) += 1;
        }
        RunCache { data_uses: Mutex::new(uses), ..Default::default() }
    }

    /// The floor of (`system`, `snr_db`, `seed`), computed with `make` the first time.
    pub(super) fn floor(
        &self,
        system: u8,
        snr_db: f64,
        seed: u64,
        make: impl FnOnce() -> Result<Floor>,
    ) -> Result<Arc<Floor>> {
        self.floors.get((system, snr_db.to_bits(), seed), make)
    }

    /// Every system's data sets of `unit`'s (SNR, seed), computed with `make` the first time.
    pub(super) fn data(
        &self,
        unit: &Unit,
        make: impl FnOnce() -> Result<Vec<SystemData>>,
    ) -> Result<Arc<Vec<SystemData>>> {
        let key = data_key(unit);
        let data = self.data.get(key, || {
            *self.data_made.lock().expect("no worker panics") += 1;
            make()
        })?;
        let mut uses = self.data_uses.lock().expect("no worker panics");
        if let Some(n) = uses.get_mut(&key) {
            *n = n.saturating_sub(1);
            if *n == 0 {
                uses.remove(&key);
                self.data.forget(&key);
            }
        }
        Ok(data)
    }

    /// Floors computed so far.
    pub fn floors_computed(&self) -> usize {
        self.floors.len()
    }

    /// Times a unit's data sets were generated and sent over the link (kept or let go since).
    pub fn data_sets_computed(&self) -> usize {
        *self.data_made.lock().expect("no worker panics")
    }
}
