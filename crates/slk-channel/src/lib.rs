//! The wireless link of slk (docs/link.md): path loss, Rayleigh block fading (i.i.d. or Gauss–Markov
//! correlated), SNR and capacity, outage, packet erasures in TDD slots, payload quantisation
//! and communication accounting; and one cell shared by many plants with its schedulers.
//!
//! ```
//! use slk_channel::{Direction, Link, LinkParams, Outage};
//! let params = LinkParams::with_snr_db(15.0);
//! assert!((Outage::of(&params).probability - 0.031).abs() < 1e-3);
//! let mut link = Link::new(params, 42)?;
//! let mut latent = [0.25, 0.75];
//! let slot = link.transmit(Direction::Uplink, &mut latent);
//! assert_eq!(link.ledger().uplink.values_attempted, 2);
//! # let _ = slot.delivered;
//! # Ok::<(), slk_channel::Error>(())
//! ```

pub mod bessel;
pub mod cell;
pub mod error;
pub mod fading;
pub mod ledger;
pub mod link;
pub mod outage;
pub mod params;
pub mod quantize;
pub mod schedule;
pub mod stats;

pub use cell::{Cell, CellParams, Grant};
pub use error::{Error, Result};
pub use fading::FadingProcess;
pub use ledger::{Counts, Direction, Ledger};
pub use link::{Link, SlotOutcome};
pub use outage::Outage;
pub use params::{Fading, LinkParams};
pub use quantize::Quantization;
pub use schedule::{Policy, Request, Scheduler};
pub use stats::LossStats;
