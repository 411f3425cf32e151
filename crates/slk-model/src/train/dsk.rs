//! Phase 1 (docs/method.md): train Ψ, Ψ⁻¹, D_A and D_B on the reference plant's data.

use serde::{Deserialize, Serialize};
use slk_sim::{Dataset, Stream};

use crate::error::{Error, Result};
use crate::train::fit::{EpochLog, EpochScratch, Fitted, Net, epoch, fit, polish};
use crate::train::refit::{REFIT_RIDGE, refit_koopman};
use crate::train::{LatentRule, LinkedData, LogicData, LogicLoss, LskConfig, Windows, complete};
use crate::{LossWeights, NetDims, NetIds, Normaliser, ParamStore, StateScale};
use slk_autodiff::optim::{Adam, AdamConfig, Schedule};

/// Phase-1 settings; the defaults train to convergence, [`DskConfig::paper`] is the paper's.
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
    /// Optimiser (default lr 6e-3, the plateau and paper presets' 2e-3; β (0.9, 0.999), ε 1e-8,
    /// λ 1e-6).
    pub adam: AdamConfig,
    /// Batch size (default 64; the plateau and paper presets 256).
    pub batch_size: usize,
    /// Epoch cap, over which a cosine schedule anneals (default 50; the plateau preset 400,
    /// the paper's 50).
    pub max_epochs: usize,
    /// Epochs without a better validation loss before stopping (default 20; paper 10).
    pub patience: usize,
    /// Relative improvement of the validation loss that counts as better (default 1e-3;
    /// paper 0).
    pub min_delta: f64,
    /// Learning-rate schedule (default a cosine down to 1e-5; the plateau preset halves after
    /// 5 flat epochs down to 1e-5; paper constant).
    pub schedule: Schedule,
    /// After the fit, replace the latent pair by the least-squares pair over the trained
    /// encoder's coordinates of the training data (default true; paper false).
    pub koopman_refit: bool,
    /// Epochs of the networks after the refit with the refitted pair held, kept if they lower
    /// the validation loss (default 10; paper 0; docs/method.md#koopman-refit).
    pub polish_epochs: usize,
    /// How the states are scaled (default by the task: one common scale for d < 4 without
    /// L5, else each its own; paper each its own).
    pub state_scale: StateScale,
    /// Seed of initialisation and shuffling (default 0).
    pub seed: u64,
    /// Phase-1 fits from different initialisations; the experiment keeps the one whose latent
    /// MPC's local gain is closest to the data controller's (default 3; the paper's preset 1;
    /// docs/method.md#restarts).
    pub restarts: usize,
}

impl Default for DskConfig {
    fn default() -> Self {
        let b = crate::train::fit::Budget::CONVERGED;
        DskConfig {
            latent_dim: 2,
            hidden: 32,
            horizon: 1,
            weights: LossWeights::default(),
            adam: AdamConfig { lr: b.lr, ..AdamConfig::default() },
            batch_size: b.batch_size,
            max_epochs: b.max_epochs,
            patience: b.patience,
            min_delta: b.min_delta,
            schedule: b.schedule,
            koopman_refit: b.koopman_refit,
            polish_epochs: b.polish_epochs,
            state_scale: b.state_scale,
            seed: 0,
            restarts: 3,
        }
    }
}

crate::train::fit::fit_fields!(DskConfig);

impl DskConfig {
    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<()> {
        let bad = |field, reason: &str| Err(Error::InvalidConfig { field, reason: reason.into() });
        if !(1..=slk_core::layout::MAX_D).contains(&self.latent_dim) {
            return bad("latent_dim", "must be in 1..=16");
        }
        if !(1..=16).contains(&self.restarts) {
            return bad("restarts", "must be in 1..=16");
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
        if self.patience == 0 {
            return bad("patience", "must be >= 1");
        }
        if !(0.0..1.0).contains(&self.min_delta) {
            return bad("min_delta", "must be in [0, 1)");
        }
        self.schedule.validate("schedule")?;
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

impl DskOutcome {
    /// The phase-1 outcome of a deployed model (a `.slk` without an LSK block), so that phase 2
    /// can adapt it: its weights as trainable parameters, its normalisation, no history.
    pub fn from_model(model: &slk_core::Model) -> Result<DskOutcome> {
        use slk_core::layout::Section;
        if model.has_lsk() {
            return Err(Error::Data(
                "the model already carries an LSK block: adapt its phase-1 model".into(),
            ));
        }
        let dm = model.dims();
        let dims = NetDims { p: dm.p, q: dm.q, d: dm.d, h1: dm.h1 };
        let (mut store, ids) = NetIds::init(dims, &mut Stream::Init { phase: 0 }.rng(0));
        let mut copy = |id, s: Section| store.get_mut(id).value.copy_from_slice(model.section(s));
        copy(ids.enc_w1, Section::EncW1);
        copy(ids.enc_b1, Section::EncB1);
        copy(ids.enc_w2, Section::EncW2);
        copy(ids.enc_b2, Section::EncB2);
        copy(ids.dec_w1, Section::DecW1);
        copy(ids.dec_b1, Section::DecB1);
        copy(ids.dec_w2, Section::DecW2);
        copy(ids.dec_b2, Section::DecB2);
        // The tape stores the Koopman pair transposed: P_A = D_Aᵀ, P_B = D_Bᵀ.
        let (d, q) = (dm.d, dm.q);
        let (da, db) = (model.section(Section::DA), model.section(Section::DB));
        store.get_mut(ids.a).value = (0..d * d).map(|k| da[(k % d) * d + k / d]).collect();
        store.get_mut(ids.b).value = (0..q * d).map(|k| db[(k % d) * q + k / d]).collect();
        let f64s = |s: Section| model.section(s).iter().map(|&v| f64::from(v)).collect::<Vec<_>>();
        let norm = Normaliser {
            x_mean: f64s(Section::XMean),
            x_std: f64s(Section::XStd),
            u_scale: f64s(Section::UScale),
        };
        let model = crate::to_core_model(&store, &ids, dims, &norm)?;
        Ok(DskOutcome { model, store, ids, dims, norm, history: Vec::new(), best_epoch: 0 })
    }
}

/// Trains the DSK model on `data` (train split; validation split for early stopping).
pub fn train_dsk(cfg: &DskConfig, data: &Dataset) -> Result<DskOutcome> {
    Ok(train(cfg, data, None, 0, None)?.0)
}

/// [`train_dsk`] from restart `restart`'s initialisation and shuffling streams (0 is
/// [`train_dsk`]'s; restart r ≥ 1 draws from the phase streams 16 + r).
pub fn train_dsk_restart(cfg: &DskConfig, data: &Dataset, restart: u8) -> Result<DskOutcome> {
    Ok(train(cfg, data, None, restart, None)?.0)
}

/// Baseline 1 of docs/method.md (individual): the phase-1 procedure on one system's data plus the
/// logic loss L4 of its mined latent rule, set up as in phase 2 (`logic`: weight, gradient,
/// window, quantile, mining epoch). Returns the model and the rule.
pub fn train_individual(
    cfg: &DskConfig,
    logic: &LskConfig,
    data: &Dataset,
) -> Result<(DskOutcome, Option<LatentRule>)> {
    logic.validate()?;
    let (train_r, val_r) = (complete(&data.train), complete(&data.validation));
    train(cfg, data, Some((logic, LogicData { train: &train_r, validation: &val_r })), 0, None)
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
    train(cfg, &data.dataset, Some((logic, logic_data)), 0, None)
}

/// Which system each trajectory of a pooled data set came from, so that L5 weighs each
/// sample's reconstruction error with its own system's gain.
struct Pool {
    /// The pooled systems.
    scenarios: Vec<slk_sim::Scenario>,
    /// Index into `scenarios` of each training trajectory.
    train: Vec<usize>,
    /// Index into `scenarios` of each validation trajectory.
    validation: Vec<usize>,
}

fn train(
    cfg: &DskConfig,
    data: &Dataset,
    logic: Option<(&LskConfig, LogicData<'_>)>,
    restart: u8,
    pool: Option<&Pool>,
) -> Result<(DskOutcome, Option<LatentRule>)> {
    cfg.validate()?;
    let norm = Normaliser::fit(&data.train, cfg.state_scale.resolve(cfg.weights.goal, cfg.latent_dim, 4))?;
    let l5 = cfg.weights.goal > 0.0;
    let (train, val, goal) = match pool {
        Some(p) if l5 => {
            let gains = p
                .scenarios
                .iter()
                .map(|s| crate::goal_gain(s, &norm))
                .collect::<std::result::Result<Vec<_>, _>>()?;
            let of = |owners: &[usize]| owners.iter().map(|&i| gains[i]).collect::<Vec<_>>();
            let train = Windows::with_gains(&data.train, &norm, cfg.horizon, &of(&p.train))?;
            let val = Windows::with_gains(&data.validation, &norm, cfg.horizon, &of(&p.validation))?;
            (train, val, None)
        }
        _ => {
            let goal = if l5 { Some(crate::goal_gain(&data.scenario, &norm)?) } else { None };
            (
                Windows::new(&data.train, &norm, cfg.horizon),
                Windows::new(&data.validation, &norm, cfg.horizon),
                goal,
            )
        }
    };
    if train.is_empty() {
        return Err(Error::Data(format!("no training window of horizon {}", cfg.horizon)));
    }
    if val.is_empty() {
        return Err(Error::Data("the validation split is empty: early stopping needs it".into()));
    }
    let dims = NetDims { p: 4, q: 1, d: cfg.latent_dim, h1: cfg.hidden };
    let (init, shuffle) = if restart == 0 { (0, 1) } else { (16 + restart, 16 + restart) };
    let mut init_rng = Stream::Init { phase: init }.rng(cfg.seed);
    let mut shuffle_rng = Stream::Shuffle { phase: shuffle }.rng(cfg.seed);
    let (mut store, ids) = NetIds::init(dims, &mut init_rng);
    let net = Net { ids: &ids, lsk: None, dims, norm: &norm, goal };
    let mut logic = logic.and_then(|(l, d)| LogicLoss::new(l, d, &norm));
    let settings = cfg.fit_settings();
    let Fitted { mut history, best_epoch } =
        fit(&settings, &net, &mut store, (&train, &val), &mut logic, &mut shuffle_rng)?;
    if cfg.koopman_refit {
        refit_koopman(&mut store, &ids, None, dims, &norm, &data.train, REFIT_RIDGE)?;
        let (epochs, first) = (cfg.polish_epochs, history.len());
        let frozen = [ids.a, ids.b];
        let windows = (&train, &val);
        history.extend(polish(
            &settings,
            epochs,
            &frozen,
            &net,
            &mut store,
            windows,
            &mut logic,
            &mut shuffle_rng,
            first,
        )?);
    }
    let model = net.export(&store)?;
    let rule = logic.and_then(LogicLoss::into_rule);
    Ok((DskOutcome { model, store, ids, dims, norm, history, best_epoch }, rule))
}

/// One phase-1 pass over `windows` with updates (the fit's epoch, for benchmarks), visiting
/// them in `order` (a fit's epoch visits them shuffled) or, given `None`, in order; returns the
/// mean loss. An index past the windows is an error.
#[allow(clippy::too_many_arguments)] // the pieces of a fit's epoch; bundling them would hide which a caller keeps
pub fn train_epoch(
    cfg: &DskConfig,
    windows: &Windows,
    order: Option<&[usize]>,
    store: &mut ParamStore,
    ids: &NetIds,
    adam: &mut Adam,
    norm: &Normaliser,
    scratch: &mut EpochScratch,
) -> Result<f64> {
    let dims = NetDims { p: 4, q: 1, d: cfg.latent_dim, h1: cfg.hidden };
    let net = Net { ids, lsk: None, dims, norm, goal: None };
    let settings = cfg.fit_settings();
    let Some(order) = order else {
        let order = scratch.take_in_order(windows.len());
        let loss = epoch(scratch, &net, store, adam, windows, &order, &settings, &mut None, 0);
        scratch.put_in_order(order);
        return loss;
    };
    if let Some(&bad) = order.iter().find(|&&w| w >= windows.len()) {
        return Err(Error::Data(format!("window {bad} in the order, of {} windows", windows.len())));
    }
    epoch(scratch, &net, store, adam, windows, order, &settings, &mut None, 0)
}

/// Baseline 2 of docs/method.md: one model on the pooled data of several systems (train,
/// validation and test splits concatenated; the normalisation is fitted on the pooled training
/// split). With L5 on, each sample's reconstruction error is weighed with its own system's
/// LQR gain (in the pooled normalisation).
pub fn train_shared(cfg: &DskConfig, datasets: &[Dataset]) -> Result<DskOutcome> {
    let first = datasets.first().ok_or_else(|| Error::Data("no data set to pool".into()))?;
    let pool = |f: fn(&Dataset) -> &Vec<slk_sim::Trajectory>| {
        datasets.iter().flat_map(f).cloned().collect::<Vec<_>>()
    };
    let owners = |f: fn(&Dataset) -> &Vec<slk_sim::Trajectory>| {
        datasets.iter().enumerate().flat_map(|(i, d)| core::iter::repeat_n(i, f(d).len())).collect::<Vec<_>>()
    };
    let pooled = Dataset {
        scenario: first.scenario,
        seed: first.seed,
        train: pool(|d| &d.train),
        validation: pool(|d| &d.validation),
        test: pool(|d| &d.test),
    };
    let systems = Pool {
        scenarios: datasets.iter().map(|d| d.scenario).collect(),
        train: owners(|d| &d.train),
        validation: owners(|d| &d.validation),
    };
    Ok(train(cfg, &pooled, None, 0, Some(&systems))?.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand::seq::SliceRandom;
    use rand_chacha::ChaCha8Rng;
    use slk_sim::{DatasetConfig, Scenario};

    fn setup() -> (DskConfig, Windows, Normaliser, ParamStore, NetIds) {
        let data = Dataset::generate(
            &Scenario::paper(3).unwrap(),
            &DatasetConfig { trajectories: 4, ..Default::default() },
            2,
        )
        .unwrap();
        let norm = Normaliser::fit(&data.train, StateScale::PerState).unwrap();
        let windows = Windows::new(&data.train, &norm, 1);
        let cfg = DskConfig { latent_dim: 2, hidden: 8, batch_size: 64, ..Default::default() };
        let (store, ids) =
            NetIds::init(NetDims { p: 4, q: 1, d: 2, h1: 8 }, &mut ChaCha8Rng::seed_from_u64(5));
        (cfg, windows, norm, store, ids)
    }

    #[test]
    fn an_epoch_given_the_order_0_to_n_is_the_in_order_epoch_and_a_shuffled_one_differs() {
        let (cfg, windows, norm, store0, ids) = setup();
        let run = |order: Option<&[usize]>| {
            let (mut store, mut adam, mut scratch) =
                (store0.clone(), Adam::new(cfg.adam), EpochScratch::default());
            let loss =
                train_epoch(&cfg, &windows, order, &mut store, &ids, &mut adam, &norm, &mut scratch).unwrap();
            (loss, store.snapshot())
        };
        let in_order: Vec<usize> = (0..windows.len()).collect();
        let mut shuffled = in_order.clone();
        shuffled.shuffle(&mut ChaCha8Rng::seed_from_u64(8));
        let (plain, by_order, other) = (run(None), run(Some(&in_order)), run(Some(&shuffled)));
        assert_eq!(plain.0.to_bits(), by_order.0.to_bits());
        assert!(plain.1 == by_order.1, "the same order gives the same weights");
        assert!(plain.1 != other.1, "another order updates the weights differently");
    }

    #[test]
    fn an_order_naming_a_window_past_the_end_is_an_error() {
        let (cfg, windows, norm, mut store, ids) = setup();
        let order = [0, windows.len()];
        let err = train_epoch(
            &cfg,
            &windows,
            Some(&order),
            &mut store,
            &ids,
            &mut Adam::new(cfg.adam),
            &norm,
            &mut EpochScratch::default(),
        )
        .unwrap_err();
        assert!(err.to_string().contains(&format!("window {}", windows.len())), "{err}");
    }
}
