//! Training: the windows a fit draws its batches from, the training data received over the
//! link, phase 1 (DSK) with the individual and shared baselines, and phase 2 (LSK) with the
//! mined latent rule and its logic loss.

mod dsk;
mod fit;
mod link_data;
mod lsk;
mod refit;
mod windows;

pub use dsk::{
    DskConfig, DskOutcome, train_dsk, train_dsk_restart, train_epoch, train_individual,
    train_individual_linked, train_shared,
};
pub use fit::{Budget, EpochLog, EpochScratch};
pub use link_data::{LinkedData, Received, collect_over_link};
pub use lsk::{
    LatentRule, LogicGradient, LskConfig, LskOutcome, Normalisation, rule_robustness, train_lsk,
    train_lsk_linked,
};
pub(crate) use lsk::{LogicData, LogicLoss, complete};
pub use refit::least_squares_koopman;
pub use windows::Windows;
