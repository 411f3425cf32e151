//! The one training loop that phase 1, phase 2 and both baselines plug into: shuffled
//! mini-batches of windows, the phase-1 losses plus the logic loss once its rule is mined,
//! Adam, a validation pass per epoch, the learning-rate schedule, early stopping and the best
//! weights restored. A phase differs only in what it loads (with or without the LSK block,
//! which blocks are frozen), its data and its normalisation.

use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::train::{LogicLoss, Windows};
use crate::{
    LossWeights, LskIds, NetDims, NetIds, NetVars, Normaliser, ParamId, ParamStore, StateScale, phase1_loss,
};
use slk_autodiff::optim::{Adam, AdamConfig, Decision, Plateau, Schedule};
use slk_autodiff::{Tape, Var};

/// Losses of one epoch.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EpochLog {
    /// Epoch (0-based).
    pub epoch: usize,
    /// Mean training loss over the epoch's batches (weighted by batch size), L4 included.
    pub train_loss: f64,
    /// Validation loss after the epoch (L1–L3 over the windows, plus the mean L4).
    pub val_loss: f64,
    /// Learning rate of the epoch.
    pub lr: f64,
}

/// The network blocks a phase trains: which leaves it loads and where gradients go.
#[derive(Clone, Copy)]
pub(crate) struct Net<'a> {
    /// The encoder, decoder and Koopman blocks.
    pub ids: &'a NetIds,
    /// The LSK adapters (phase 2).
    pub lsk: Option<&'a LskIds>,
    /// Dimensions.
    pub dims: NetDims,
    /// Normalisation of the data and the exported model.
    pub norm: &'a Normaliser,
    /// L5's gain in normalised units, when L5 is on.
    pub goal: Option<[f64; 4]>,
}

impl Net<'_> {
    /// Loads the network (and L5's gain) onto a fresh tape.
    pub(crate) fn load(&self, tape: &mut Tape<f32>, store: &ParamStore) -> NetVars {
        tape.reset();
        let mut nv = self.ids.load_with(tape, store, self.lsk);
        if let Some(k) = self.goal {
            nv.goal = Some(tape.input_with(4, 1, |d| d.iter_mut().zip(k).for_each(|(d, k)| *d = k as f32)));
        }
        nv
    }

    /// The deployable model of `store`.
    pub(crate) fn export(&self, store: &ParamStore) -> Result<slk_core::Model> {
        Ok(crate::to_core_model_with(store, self.ids, self.lsk, self.dims, self.norm)?)
    }
}

/// What every fit is told, whichever phase runs it.
#[derive(Debug, Clone, Copy)]
pub(crate) struct FitSettings {
    /// L1–L3 (and L5) weights.
    pub weights: LossWeights,
    /// Optimiser.
    pub adam: AdamConfig,
    /// Mini-batch size.
    pub batch_size: usize,
    /// Epoch cap.
    pub max_epochs: usize,
    /// Epochs without a better validation loss before stopping.
    pub patience: usize,
    /// Relative improvement that counts as better.
    pub min_delta: f64,
    /// Learning-rate schedule.
    pub schedule: Schedule,
}

/// How long and how a fit trains: the fields the presets set (docs/method.md, "training
/// presets"); the one place their values are written.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Budget {
    /// Mini-batch size.
    pub batch_size: usize,
    /// Epoch cap.
    pub max_epochs: usize,
    /// Epochs without a better validation loss before stopping.
    pub patience: usize,
    /// Relative improvement that counts as better.
    pub min_delta: f64,
    /// Learning-rate schedule.
    pub schedule: Schedule,
    /// Adam's initial learning rate.
    pub lr: f64,
    /// Whether the least-squares Koopman refit follows the fit.
    pub koopman_refit: bool,
    /// Epochs of polish after the refit.
    pub polish_epochs: usize,
    /// How the states are scaled.
    pub state_scale: StateScale,
}

impl Budget {
    /// The default: mini-batches of 64, Adam at 6e-3 annealed along a cosine to 1e-5 over 50
    /// epochs (stopped earlier after 20 flat ones), the best weights kept, then the
    /// least-squares refit and 10 epochs of polish; the state scale by the fit's task
    /// ([`StateScale::Auto`]). A quarter of the batch takes four times the Adam steps per
    /// epoch, so a third of the epochs takes more steps than the 150 epochs of 256 before it,
    /// for about 0.6 of their training time, at a mean NRMSE as low or lower (docs/method.md,
    /// "training presets").
    pub const CONVERGED: Budget = Budget {
        batch_size: 64,
        max_epochs: 50,
        patience: 20,
        min_delta: 1e-3,
        schedule: Schedule::COSINE,
        lr: 6e-3,
        koopman_refit: true,
        polish_epochs: 10,
        state_scale: StateScale::Auto,
    };
    /// Phase 2's default: [`Budget::CONVERGED`] over 100 epochs (phase 2 trains on a tenth of
    /// the data, so each of its epochs is a tenth of the batches).
    pub const CONVERGED_PHASE2: Budget = Budget { max_epochs: 100, ..Budget::CONVERGED };
    /// The `plateau` preset (the default before the cosine): mini-batches of 256, Adam at
    /// 2e-3, halved after 5 flat epochs down to 1e-5, until 20 epochs without a better
    /// validation loss or 400 epochs; then the refit and polish as [`Budget::CONVERGED`].
    pub const PLATEAU: Budget = Budget {
        batch_size: 256,
        max_epochs: 400,
        schedule: Schedule::PLATEAU,
        lr: 2e-3,
        ..Budget::CONVERGED
    };
    /// Phase 2 in the `plateau` preset: a cap of 1000 epochs. The adapted fits train on a
    /// tenth of the data and converge slowly there: with a cap of 400, 95 of the default
    /// run's 320 phase-2 fits stopped at the cap still improving, at 1000 one did.
    pub const PLATEAU_PHASE2: Budget = Budget { max_epochs: 1000, ..Budget::PLATEAU };
    /// The paper's literal training: mini-batches of 256, 50 epochs, patience 10, constant
    /// learning rate 2e-3, no refit, each state scaled by its own standard deviation.
    pub const PAPER: Budget = Budget {
        batch_size: 256,
        max_epochs: 50,
        patience: 10,
        min_delta: 0.0,
        schedule: Schedule::Constant,
        lr: 2e-3,
        koopman_refit: false,
        polish_epochs: 0,
        state_scale: StateScale::PerState,
    };
}

/// The shared training fields of a phase's config (`weights`, `adam`, `batch_size` and the
/// [`Budget`]'s): what the fit loop is told, a budget laid over them, the paper's preset.
macro_rules! fit_fields {
    ($config:ident) => {
        impl $config {
            /// The paper's literal training (`Budget::PAPER`) over the other defaults.
            pub fn paper() -> Self {
                Self::default().with_budget(crate::train::fit::Budget::PAPER)
            }

            /// These settings with the budget `b`.
            pub const fn with_budget(self, b: crate::train::fit::Budget) -> Self {
                $config {
                    batch_size: b.batch_size,
                    max_epochs: b.max_epochs,
                    patience: b.patience,
                    min_delta: b.min_delta,
                    schedule: b.schedule,
                    adam: slk_autodiff::optim::AdamConfig { lr: b.lr, ..self.adam },
                    koopman_refit: b.koopman_refit,
                    polish_epochs: b.polish_epochs,
                    state_scale: b.state_scale,
                    ..self
                }
            }

            /// What the shared fit loop is told.
            pub(crate) fn fit_settings(&self) -> crate::train::fit::FitSettings {
                crate::train::fit::FitSettings {
                    weights: self.weights,
                    adam: self.adam,
                    batch_size: self.batch_size,
                    max_epochs: self.max_epochs,
                    patience: self.patience,
                    min_delta: self.min_delta,
                    schedule: self.schedule,
                }
            }
        }
    };
}
pub(crate) use fit_fields;

/// The loss history and the epoch whose weights were kept.
pub(crate) struct Fitted {
    pub history: Vec<EpochLog>,
    pub best_epoch: usize,
}

/// Reusable buffers of a training or validation pass (the tape and its leaves, the indices of
/// an in-order pass).
#[derive(Default)]
pub struct EpochScratch {
    tape: Tape<f32>,
    xs: Vec<Var>,
    us: Vec<Var>,
    in_order: Vec<usize>,
}

impl EpochScratch {
    /// The indices 0..n of an in-order pass, taken out of the scratch (kept from the last pass
    /// of that length; give them back with [`EpochScratch::put_in_order`]).
    pub(crate) fn take_in_order(&mut self, n: usize) -> Vec<usize> {
        let mut idx = core::mem::take(&mut self.in_order);
        if idx.len() != n {
            idx.clear();
            idx.extend(0..n);
        }
        idx
    }

    /// Returns the indices [`EpochScratch::take_in_order`] gave.
    pub(crate) fn put_in_order(&mut self, idx: Vec<usize>) {
        self.in_order = idx;
    }
}

/// One pass over `windows` in `order` with an Adam step per batch; the mean loss (L4 added
/// when `logic` has its rule).
#[allow(clippy::too_many_arguments)] // the pieces of one step; bundling them would hide which a phase sets
pub(crate) fn epoch(
    s: &mut EpochScratch,
    net: &Net<'_>,
    store: &mut ParamStore,
    adam: &mut Adam,
    windows: &Windows,
    order: &[usize],
    cfg: &FitSettings,
    logic: &mut Option<LogicLoss<'_>>,
    epoch: usize,
) -> Result<f64> {
    let mut sum = 0.0;
    let mut chunks = order.chunks(cfg.batch_size).peekable();
    while let Some(chunk) = chunks.next() {
        let mut nv = net.load(&mut s.tape, store);
        if let Some(g) = windows.batch(&mut s.tape, chunk, &mut s.xs, &mut s.us) {
            nv.goal = Some(g);
        }
        let lv = phase1_loss(&mut s.tape, &nv, &s.xs, &s.us, &cfg.weights);
        let mut total = lv.total;
        let mut loss = f64::from(s.tape.value(total)[0]);
        if let Some(l) = logic {
            let (t, v) = l.add(&mut s.tape, &nv, total)?;
            (total, loss) = (t, loss + v);
        }
        if !loss.is_finite() {
            return Err(Error::Diverged { epoch, loss });
        }
        sum += loss * chunk.len() as f64;
        s.tape.backward(total);
        if let Some(next) = chunks.peek() {
            windows.prefetch(next);
        }
        store.zero_grad();
        net.ids.accumulate_with(&s.tape, &nv, store, net.lsk);
        adam.step(store);
    }
    Ok(sum / order.len().max(1) as f64)
}

/// Windows per pass of a validation: a fixed size, whatever the training batch, since no step
/// follows a pass and larger passes spread the tape's fixed cost over more rows.
pub(crate) const VALIDATION_CHUNK: usize = 256;

/// Mean L1–L3 (+ L5) over `windows` without gradients (in passes of [`VALIDATION_CHUNK`]),
/// plus the logic loss's validation term.
fn validation(
    s: &mut EpochScratch,
    net: &Net<'_>,
    store: &ParamStore,
    windows: &Windows,
    cfg: &FitSettings,
    logic: &mut Option<LogicLoss<'_>>,
) -> Result<f64> {
    let idx = s.take_in_order(windows.len());
    let mut total = 0.0;
    for chunk in idx.chunks(VALIDATION_CHUNK) {
        let mut nv = net.load(&mut s.tape, store);
        if let Some(g) = windows.batch(&mut s.tape, chunk, &mut s.xs, &mut s.us) {
            nv.goal = Some(g);
        }
        let lv = phase1_loss(&mut s.tape, &nv, &s.xs, &s.us, &cfg.weights);
        total += f64::from(s.tape.value(lv.total)[0]) * chunk.len() as f64;
    }
    s.put_in_order(idx);
    let mut v = total / windows.len().max(1) as f64;
    if let Some(l) = logic {
        v += l.validation(&mut s.tape, |t| net.load(t, store))?;
    }
    Ok(v)
}

/// Trains `store` on `train` until the validation loss on `val` stops improving (or the epoch
/// cap), then restores the best weights. The logic loss's rule is mined at its epoch from the
/// model of the weights then; the best loss is forgotten at that point, since the loss changed.
pub(crate) fn fit(
    cfg: &FitSettings,
    net: &Net<'_>,
    store: &mut ParamStore,
    data: (&Windows, &Windows),
    logic: &mut Option<LogicLoss<'_>>,
    shuffle: &mut ChaCha8Rng,
) -> Result<Fitted> {
    fit_from(cfg, net, store, data, logic, shuffle, 0)
}

/// [`fit`] numbering its epochs from `first`.
fn fit_from(
    cfg: &FitSettings,
    net: &Net<'_>,
    store: &mut ParamStore,
    (train, val): (&Windows, &Windows),
    logic: &mut Option<LogicLoss<'_>>,
    shuffle: &mut ChaCha8Rng,
    first: usize,
) -> Result<Fitted> {
    if train.is_empty() || val.is_empty() {
        return Err(Error::Data("a fit needs training and validation windows".into()));
    }
    let mut s = EpochScratch::default();
    let mut adam = Adam::new(cfg.adam);
    let mut stop = Plateau::new(cfg.schedule, cfg.adam.lr, cfg.patience, cfg.min_delta, cfg.max_epochs);
    let mut order: Vec<usize> = (0..train.len()).collect();
    let mut history = Vec::new();
    let (mut best_epoch, mut best_snap) = (first, store.snapshot());
    for e in first..first + cfg.max_epochs {
        if let Some(l) = logic
            && l.mine_at(e, || net.export(store))?
        {
            stop.reset_best();
        }
        order.shuffle(shuffle);
        let lr = adam.lr();
        let train_loss = epoch(&mut s, net, store, &mut adam, train, &order, cfg, logic, e)?;
        let val_loss = validation(&mut s, net, store, val, cfg, logic)?;
        if !val_loss.is_finite() {
            return Err(Error::Diverged { epoch: e, loss: val_loss });
        }
        history.push(EpochLog { epoch: e, train_loss, val_loss, lr });
        match stop.observe(val_loss) {
            Decision::Improved => (best_epoch, best_snap) = (e, store.snapshot()),
            Decision::Continue(_) => {}
            Decision::Stop => break,
        }
        adam.set_lr(stop.lr());
    }
    store.restore(&best_snap);
    Ok(Fitted { history, best_epoch })
}

/// Learning rate of the polish as a share of the fit's own (docs/method.md#koopman-refit).
pub(crate) const POLISH_LR_SHARE: f64 = 0.25;

/// The polish after a Koopman refit: `epochs` more epochs of the networks with the `frozen`
/// blocks (the refitted latent pair) held, at [`POLISH_LR_SHARE`] of the learning rate, so
/// the decoder meets the refitted pair; kept only if it lowers the validation loss. Its
/// epochs are numbered on from `first` and returned for the history.
#[allow(clippy::too_many_arguments)] // fit's pieces plus what the polish holds
pub(crate) fn polish(
    cfg: &FitSettings,
    epochs: usize,
    frozen: &[ParamId],
    net: &Net<'_>,
    store: &mut ParamStore,
    (train, val): (&Windows, &Windows),
    logic: &mut Option<LogicLoss<'_>>,
    shuffle: &mut ChaCha8Rng,
    first: usize,
) -> Result<Vec<EpochLog>> {
    if epochs == 0 {
        return Ok(Vec::new());
    }
    let before = validation(&mut EpochScratch::default(), net, store, val, cfg, logic)?;
    let kept = store.snapshot();
    let was: Vec<bool> = frozen.iter().map(|&id| store.get(id).trainable).collect();
    for &id in frozen {
        store.get_mut(id).trainable = false;
    }
    let mut adam = cfg.adam;
    adam.lr *= POLISH_LR_SHARE;
    let settings = FitSettings { max_epochs: epochs, adam, ..*cfg };
    let fitted = fit_from(&settings, net, store, (train, val), logic, shuffle, first);
    for (&id, &t) in frozen.iter().zip(&was) {
        store.get_mut(id).trainable = t;
    }
    let Fitted { history, best_epoch } = fitted?;
    let best = history.iter().find(|h| h.epoch == best_epoch).map_or(f64::INFINITY, |h| h.val_loss);
    if best >= before {
        store.restore(&kept);
    }
    Ok(history)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::train::DskConfig;
    use crate::{NetDims, NetIds, Normaliser, StateScale};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use slk_sim::{Dataset, DatasetConfig, Scenario};

    #[test]
    fn a_validation_pass_gives_the_same_bits_whatever_the_training_batch() {
        let config = DatasetConfig { trajectories: 20, ..Default::default() };
        let data = Dataset::generate(&Scenario::paper(2).unwrap(), &config, 3).unwrap();
        let norm = Normaliser::fit(&data.train, StateScale::PerState).unwrap();
        let val = Windows::new(&data.validation, &norm, 1);
        assert!(val.len() > 2 * VALIDATION_CHUNK, "several passes: {}", val.len());
        let dims = NetDims { p: 4, q: 1, d: 2, h1: 8 };
        let (store, ids) = NetIds::init(dims, &mut ChaCha8Rng::seed_from_u64(1));
        let net = Net { ids: &ids, lsk: None, dims, norm: &norm, goal: None };
        let loss = |batch_size| {
            let cfg = DskConfig { latent_dim: 2, hidden: 8, batch_size, ..Default::default() }.fit_settings();
            validation(&mut EpochScratch::default(), &net, &store, &val, &cfg, &mut None).unwrap()
        };
        let at_256 = loss(256);
        assert!(at_256.is_finite() && at_256 > 0.0, "{at_256}");
        for batch_size in [1, 64, 100, 1000] {
            assert_eq!(loss(batch_size).to_bits(), at_256.to_bits(), "batch {batch_size}");
        }
    }
}
