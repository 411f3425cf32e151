//! Phase 1 (SPEC §4): train Ψ, Ψ⁻¹, D_A and D_B on the reference plant's data.

use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use slk_sim::Dataset;

use crate::autodiff::{Tape, Var};
use crate::error::{Error, Result};
use crate::model::ParamStore;
use crate::model::{LossWeights, NetDims, NetIds, Normaliser, phase1_loss, to_core_model};
use crate::optim::{Adam, AdamConfig};
use crate::train::LinkedData;
use crate::train::Windows;
use crate::train::{LatentRule, LogicData, LogicLoss, LskConfig, complete};

/// Phase-1 settings; the defaults are the paper's (SPEC §4).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DskConfig {
    /// Latent dimension d (default 2).
    pub latent_dim: usize,
    /// Hidden width h1 (default 32).
    pub hidden: usize,
    /// Prediction depth H of the losses (default 1, up to 50).
    pub horizon: usize,
    /// Loss weights (default 0.1, 0.75, 0.75).
    pub weights: LossWeights,
    /// Optimiser (default lr 2e-3, β (0.9, 0.999), ε 1e-8, λ 1e-6).
    pub adam: AdamConfig,
    /// Batch size (default 256).
    pub batch_size: usize,
    /// Epoch cap (default 50).
    pub max_epochs: usize,
    /// Epochs without a better validation loss before stopping (default 10).
    pub patience: usize,
    /// Seed of initialisation and shuffling (default 0).
    pub seed: u64,
}

impl Default for DskConfig {
    fn default() -> Self {
        DskConfig {
            latent_dim: 2,
            hidden: 32,
            horizon: 1,
            weights: LossWeights::default(),
            adam: AdamConfig::default(),
            batch_size: 256,
            max_epochs: 50,
            patience: 10,
            seed: 0,
        }
    }
}

impl DskConfig {
    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<()> {
        let bad = |field, reason: &str| Err(Error::InvalidConfig { field, reason: reason.into() });
        if !(1..=slk_core::layout::MAX_D).contains(&self.latent_dim) {
            return bad("latent_dim", "must be in 1..=16");
        }
        if !(1..=slk_core::layout::MAX_H1).contains(&self.hidden) {
            return bad("hidden", "must be in 1..=128");
        }
        if !(1..=50).contains(&self.horizon) {
            return bad("horizon", "must be in 1..=50");
        }
        if self.batch_size == 0 {
            return bad("batch_size", "must be >= 1");
        }
        if self.max_epochs == 0 {
            return bad("max_epochs", "must be >= 1");
        }
        let w = self.weights;
        for (field, v) in [
            ("weights.reconstruction", w.reconstruction),
            ("weights.latent", w.latent),
            ("weights.prediction", w.prediction),
            ("weights.goal", w.goal),
            ("adam.weight_decay", self.adam.weight_decay),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(field, "must be finite and >= 0");
            }
        }
        if !(self.adam.lr.is_finite() && self.adam.lr > 0.0) {
            return bad("adam.lr", "must be finite and > 0");
        }
        for (field, v) in [("adam.beta1", self.adam.beta1), ("adam.beta2", self.adam.beta2)] {
            if !(0.0..1.0).contains(&v) {
                return bad(field, "must be in [0, 1)");
            }
        }
        if !(self.adam.eps.is_finite() && self.adam.eps > 0.0) {
            return bad("adam.eps", "must be finite and > 0");
        }
        Ok(())
    }
}

/// Losses of one epoch.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EpochLog {
    /// Epoch (0-based).
    pub epoch: usize,
    /// Mean training loss over the epoch's batches (weighted by batch size).
    pub train_loss: f64,
    /// Validation loss after the epoch.
    pub val_loss: f64,
}

/// What phase 1 returns.
#[derive(Debug, Clone)]
pub struct DskOutcome {
    /// The deployable model (best validation weights).
    pub model: slk_core::Model,
    /// The trained parameters.
    pub store: ParamStore,
    /// Where each block lives in `store`.
    pub ids: NetIds,
    /// Dimensions.
    pub dims: NetDims,
    /// The normalisation fitted on the training split.
    pub norm: Normaliser,
    /// Per-epoch losses.
    pub history: Vec<EpochLog>,
    /// Epoch whose weights were kept.
    pub best_epoch: usize,
}

/// Reusable buffers of a training or evaluation pass, and L5's gain when it is on.
struct Scratch {
    tape: Tape<f32>,
    xs: Vec<Var>,
    us: Vec<Var>,
    goal: Option<[f64; 4]>,
}

/// Loads the network (and L5's gain) onto a fresh tape.
fn load(s: &mut Scratch, ids: &NetIds, store: &ParamStore) -> crate::model::NetVars {
    s.tape.reset();
    let mut nv = ids.load(&mut s.tape, store);
    if let Some(k) = s.goal {
        nv.goal = Some(s.tape.input_with(4, 1, |d| d.iter_mut().zip(k).for_each(|(d, k)| *d = k as f32)));
    }
    nv
}

/// Mean loss over `windows` (batches of `batch`), without gradients.
fn mean_loss(s: &mut Scratch, w: &Windows, ids: &NetIds, store: &ParamStore, cfg: &DskConfig) -> f64 {
    let idx: Vec<usize> = (0..w.len()).collect();
    let mut total = 0.0;
    for chunk in idx.chunks(cfg.batch_size) {
        let nv = load(s, ids, store);
        w.batch(&mut s.tape, chunk, &mut s.xs, &mut s.us);
        let lv = phase1_loss(&mut s.tape, &nv, &s.xs, &s.us, &cfg.weights);
        total += f64::from(s.tape.value(lv.total)[0]) * chunk.len() as f64;
    }
    total / w.len() as f64 + cfg.adam.weight_decay * store.decay_norm()
}

/// Trains the DSK model on `data` (train split; validation split for early stopping).
pub fn train_dsk(cfg: &DskConfig, data: &Dataset) -> Result<DskOutcome> {
    Ok(train(cfg, data, None)?.0)
}

/// Baseline 1 of SPEC §4 (individual): the phase-1 procedure on one system's data plus the
/// logic loss L4 of its mined latent rule, set up as in phase 2 (`logic`: weight, gradient,
/// window, quantile, mining epoch). Returns the model and the rule.
pub fn train_individual(
    cfg: &DskConfig,
    logic: &LskConfig,
    data: &Dataset,
) -> Result<(DskOutcome, Option<LatentRule>)> {
    logic.validate()?;
    let (train_r, val_r) = (complete(&data.train), complete(&data.validation));
    train(cfg, data, Some((logic, LogicData { train: &train_r, validation: &val_r })))
}

/// Baseline 1 on data received over the link (the logic loss on the original time axis, lost
/// samples held, as in [`crate::train::train_lsk_linked`]).
pub fn train_individual_linked(
    cfg: &DskConfig,
    logic: &LskConfig,
    data: &LinkedData,
) -> Result<(DskOutcome, Option<LatentRule>)> {
    logic.validate()?;
    let logic_data = LogicData { train: &data.received_train, validation: &data.received_validation };
    train(cfg, &data.dataset, Some((logic, logic_data)))
}

fn train(
    cfg: &DskConfig,
    data: &Dataset,
    logic: Option<(&LskConfig, LogicData<'_>)>,
) -> Result<(DskOutcome, Option<LatentRule>)> {
    cfg.validate()?;
    let norm = Normaliser::fit(&data.train)?;
    let train = Windows::new(&data.train, &norm, cfg.horizon);
    let val = Windows::new(&data.validation, &norm, cfg.horizon);
    if train.is_empty() {
        return Err(Error::Data(format!("no training window of horizon {}", cfg.horizon)));
    }
    if val.is_empty() {
        return Err(Error::Data("the validation split is empty: early stopping needs it".into()));
    }
    let dims = NetDims { p: 4, q: 1, d: cfg.latent_dim, h1: cfg.hidden };
    let mut init_rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let mut shuffle_rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    shuffle_rng.set_stream(1);
    let (mut store, ids) = NetIds::init(dims, &mut init_rng);
    let mut adam = Adam::new(cfg.adam);
    let goal =
        if cfg.weights.goal > 0.0 { Some(crate::model::goal_gain(&data.scenario, &norm)?) } else { None };
    let mut s = Scratch { tape: Tape::new(), xs: Vec::new(), us: Vec::new(), goal };
    let mut order: Vec<usize> = (0..train.len()).collect();
    let mut history = Vec::new();
    let (mut best, mut best_epoch, mut best_snap) = (f64::INFINITY, 0, store.snapshot());
    let mut logic = logic.and_then(|(l, d)| LogicLoss::new(l, d, &norm));
    for epoch in 0..cfg.max_epochs {
        if let Some(l) = &mut logic
            && l.mine_at(epoch, || Ok(to_core_model(&store, &ids, dims, &norm)?))?
        {
            best = f64::INFINITY; // the loss changes here: earlier epochs are not comparable
        }
        order.shuffle(&mut shuffle_rng);
        let mut sum = 0.0;
        for chunk in order.chunks(cfg.batch_size) {
            let nv = load(&mut s, &ids, &store);
            train.batch(&mut s.tape, chunk, &mut s.xs, &mut s.us);
            let lv = phase1_loss(&mut s.tape, &nv, &s.xs, &s.us, &cfg.weights);
            let mut total = lv.total;
            let mut loss = f64::from(s.tape.value(total)[0]);
            if let Some(l) = &mut logic {
                let (t, v) = l.add(&mut s.tape, &nv, total)?;
                (total, loss) = (t, loss + v);
            }
            if !loss.is_finite() {
                return Err(Error::Diverged { epoch, loss });
            }
            sum += loss * chunk.len() as f64;
            s.tape.backward(total);
            store.zero_grad();
            ids.accumulate(&s.tape, &nv, &mut store);
            adam.step(&mut store);
        }
        let mut val_loss = mean_loss(&mut s, &val, &ids, &store, cfg);
        if let Some(l) = &logic {
            val_loss += l.validation(&mut s.tape, |t| {
                t.reset();
                ids.load(t, &store)
            })?;
        }
        if !val_loss.is_finite() {
            return Err(Error::Diverged { epoch, loss: val_loss });
        }
        history.push(EpochLog { epoch, train_loss: sum / train.len() as f64, val_loss });
        if val_loss < best {
            (best, best_epoch, best_snap) = (val_loss, epoch, store.snapshot());
        } else if epoch - best_epoch >= cfg.patience {
            break;
        }
    }
    store.restore(&best_snap);
    let model = to_core_model(&store, &ids, dims, &norm)?;
    let rule = logic.and_then(LogicLoss::into_rule);
    Ok((DskOutcome { model, store, ids, dims, norm, history, best_epoch }, rule))
}

/// One pass over `windows` with updates, for benchmarks: returns the mean loss.
pub fn train_epoch(
    cfg: &DskConfig,
    windows: &Windows,
    store: &mut ParamStore,
    ids: &NetIds,
    adam: &mut Adam,
    tape: &mut Tape<f32>,
) -> f64 {
    let (mut xs, mut us) = (Vec::new(), Vec::new());
    let idx: Vec<usize> = (0..windows.len()).collect();
    let mut sum = 0.0;
    for chunk in idx.chunks(cfg.batch_size) {
        tape.reset();
        let nv = ids.load(tape, store);
        windows.batch(tape, chunk, &mut xs, &mut us);
        let lv = phase1_loss(tape, &nv, &xs, &us, &cfg.weights);
        sum += f64::from(tape.value(lv.total)[0]) * chunk.len() as f64;
        tape.backward(lv.total);
        store.zero_grad();
        ids.accumulate(tape, &nv, store);
        adam.step(store);
    }
    sum / windows.len() as f64
}

/// Baseline 2 of SPEC §4: one model on the pooled data of several systems (train, validation
/// and test splits concatenated; the normalisation is fitted on the pooled training split).
/// L5 needs one system's LQR gain, so it must be off here.
pub fn train_shared(cfg: &DskConfig, datasets: &[Dataset]) -> Result<DskOutcome> {
    let first = datasets.first().ok_or_else(|| Error::Data("no data set to pool".into()))?;
    if cfg.weights.goal > 0.0 {
        return Err(Error::InvalidConfig {
            field: "weights.goal",
            reason: "the shared baseline pools systems with different LQR gains; L5 must be 0".into(),
        });
    }
    let pool = |f: fn(&Dataset) -> &Vec<slk_sim::Trajectory>| {
        datasets.iter().flat_map(f).cloned().collect::<Vec<_>>()
    };
    let pooled = Dataset {
        scenario: first.scenario,
        seed: first.seed,
        train: pool(|d| &d.train),
        validation: pool(|d| &d.validation),
        test: pool(|d| &d.test),
    };
    train_dsk(cfg, &pooled)
}
