//! Phase 2 (docs/method.md): per target system, adapt the reference model with identity-initialised
//! LSK adapters L_A, L_B while D_A, D_B stay frozen, fine-tuning Ψ and Ψ⁻¹ on a tenth of the
//! data, with the logic loss L4 = ReLU(−ρ(s, φ̃)) of the mined latent rule.
//!
//! The latent rule (interpretation, docs/method.md): s is the first latent component of the one-step
//! predictions along a trajectory; `φ̃ = always[a,b]((s >= β̃ − ε̃) && (s <= β̃ + ε̃))` with β̃ the
//! median of the encoded first component over the rule window of system j's training data and
//! ε̃ its `quantile`-th absolute deviation, mined after `mine_after` epochs. The loss gradient
//! comes from slk-stl (exact sub-gradient or smooth) and enters the tape as the constant
//! `∂L4/∂s` dotted with the predictions, whose gradient is exactly that.

use core::ops::{Range, RangeInclusive};

use serde::{Deserialize, Serialize};
use slk_sim::{Dataset, Stream, Trajectory};
use slk_stl::{CompiledGradient, Formula, Params, Ties, Trace};

use crate::error::{Error, Result};
use crate::train::fit::{EpochLog, Fitted, Net, fit, polish};
use crate::train::refit::{REFIT_RIDGE, refit_koopman};
use crate::train::{DskOutcome, LinkedData, Received, Windows};
use crate::{LossWeights, LskIds, NetIds, NetVars, Normaliser, ParamStore, StateScale, encode, koopman_step};
use slk_autodiff::optim::{AdamConfig, Schedule};
use slk_autodiff::{Real, Tape, Var};

/// How the logic loss is differentiated.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum LogicGradient {
    /// Exact robustness, sub-gradient through the arg-min (default); ties to the first.
    Exact,
    /// Smooth robustness with this temperature.
    Smooth {
        /// Soft min/max temperature.
        temperature: f64,
    },
}

/// Which normalisation statistics phase 2 uses (docs/method.md, an interpretation).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Normalisation {
    /// The reference system's, as phase 1 fitted them.
    Reference,
    /// Refitted on the target system's training data and stored in its model (default;
    /// docs/decisions/control-defaults.md).
    #[default]
    PerSystem,
}

/// Phase-2 settings; defaults follow docs/method.md.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LskConfig {
    /// L1–L3 weights (default 0.1, 0.75, 0.75).
    pub weights: LossWeights,
    /// L4 weight (default 0.1).
    pub logic_weight: f64,
    /// How L4 is differentiated (default exact).
    pub logic_gradient: LogicGradient,
    /// First and last sample of the rule window (default 151, 251).
    pub rule_window: (u64, u64),
    /// Quantile of |s − β̃| giving ε̃ (default 0.95; 0 gives the literal rule ε̃ = 0).
    pub quantile: f64,
    /// Epochs before the rule is mined and L4 switched on (default 3).
    pub mine_after: usize,
    /// Optimiser (default lr 6e-3, the plateau and paper presets' 2e-3; docs/method.md).
    pub adam: AdamConfig,
    /// Prediction depth H of the losses (default 1, up to 50).
    pub horizon: usize,
    /// Batch size of the windows (default 64; the plateau and paper presets 256).
    pub batch_size: usize,
    /// Epoch cap, over which a cosine schedule anneals (default 100; the plateau preset 1000,
    /// the paper's 50).
    pub max_epochs: usize,
    /// Early-stopping patience (default 20; paper 10).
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
    /// Epochs of the networks after the refit with the adapters held, kept if they lower the
    /// validation loss (default 10; paper 0).
    pub polish_epochs: usize,
    /// Seed of the shuffling (default 0).
    pub seed: u64,
    /// Normalisation statistics (default refitted per system).
    pub normalisation: Normalisation,
    /// How the per-system reading scales the target's states (default by the task, as in
    /// phase 1; paper each its own; the reference reading keeps phase 1's).
    pub state_scale: StateScale,
    /// Phase-2 fits on a target, one from each of the best-ranked phase-1 restarts; the
    /// experiment keeps the one whose latent MPC's local gain is closest to the target's data
    /// controller (default 2; paper 1; docs/method.md#restarts).
    pub restarts: usize,
}

impl Default for LskConfig {
    fn default() -> Self {
        let b = crate::train::fit::Budget::CONVERGED_PHASE2;
        LskConfig {
            weights: LossWeights::default(),
            logic_weight: 0.1,
            logic_gradient: LogicGradient::Exact,
            rule_window: (151, 251),
            quantile: 0.95,
            mine_after: 3,
            adam: AdamConfig { lr: b.lr, ..AdamConfig::default() },
            horizon: 1,
            batch_size: b.batch_size,
            max_epochs: b.max_epochs,
            patience: b.patience,
            min_delta: b.min_delta,
            schedule: b.schedule,
            koopman_refit: b.koopman_refit,
            polish_epochs: b.polish_epochs,
            seed: 0,
            normalisation: Normalisation::PerSystem,
            state_scale: b.state_scale,
            restarts: 2,
        }
    }
}

crate::train::fit::fit_fields!(LskConfig);

impl LskConfig {
    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<()> {
        let bad = |field, reason: &str| Err(Error::InvalidConfig { field, reason: reason.into() });
        if !(self.logic_weight.is_finite() && self.logic_weight >= 0.0) {
            return bad("logic_weight", "must be finite and >= 0");
        }
        if !(1..=16).contains(&self.restarts) {
            return bad("restarts", "must be in 1..=16");
        }
        if let LogicGradient::Smooth { temperature } = self.logic_gradient
            && !slk_stl::TEMPERATURES.contains(&temperature)
        {
            return bad("logic_gradient.temperature", "must be in [1e-300, 1e300] (slk_stl::TEMPERATURES)");
        }
        if self.rule_window.0 > self.rule_window.1 {
            return bad("rule_window", "first sample must be <= last");
        }
        if !(0.0..=1.0).contains(&self.quantile) {
            return bad("quantile", "must be in [0, 1]");
        }
        if self.batch_size == 0 || self.max_epochs == 0 || self.patience == 0 {
            return bad("batch_size/max_epochs/patience", "must be >= 1");
        }
        if !(1..=50).contains(&self.horizon) {
            return bad("horizon", "must be in 1..=50");
        }
        if !(0.0..1.0).contains(&self.min_delta) {
            return bad("min_delta", "must be in [0, 1)");
        }
        self.schedule.validate("schedule")?;
        Ok(())
    }
}

/// The mined latent rule.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LatentRule {
    /// β̃.
    pub beta: f64,
    /// ε̃.
    pub epsilon: f64,
    /// The rule as STL text over the signal `s`.
    pub text: String,
}

impl LatentRule {
    pub(crate) fn formula(&self) -> Formula {
        slk_stl::parse(&self.text).expect("the rule text is generated in the grammar")
    }
}

/// What phase 2 returns.
#[derive(Debug, Clone)]
pub struct LskOutcome {
    /// The deployable model with its LSK block (best validation weights).
    pub model: slk_core::Model,
    /// The parameters (DSK frozen, adapters and fine-tuned networks).
    pub store: ParamStore,
    /// Network blocks.
    pub ids: NetIds,
    /// Adapter blocks.
    pub lsk: LskIds,
    /// The latent rule, once mined.
    pub rule: Option<LatentRule>,
    /// Per-epoch losses, L4 included once the rule is mined.
    pub history: Vec<EpochLog>,
    /// Epoch whose weights were kept.
    pub best_epoch: usize,
}

/// One trajectory, normalised, as the logic loss uses it.
pub(crate) struct NormTraj {
    x: Vec<f32>,
    u: Vec<f32>,
    steps: usize,
    /// For each sample i of the signal (s_0 = Ψ(x_0)[0], s_{k+1} = z̃_{k+1}[0]), the sample that
    /// stands in for it: itself when its state arrived (x_0 for s_0, x_k for s_{k+1}), else
    /// the last one that did (sample-and-hold, the first available one before any).
    src: Vec<usize>,
}

pub(crate) fn normalise(t: &Received, norm: &Normaliser) -> NormTraj {
    let x = t
        .states
        .iter()
        .flat_map(|s| (0..4).map(move |i| ((s[i] - norm.x_mean[i]) / norm.x_std[i]) as f32))
        .collect();
    let u = t.inputs.iter().map(|&u| (u / norm.u_scale[0]) as f32).collect();
    let steps = t.inputs.len();
    let avail = |i: usize| t.delivered[i.saturating_sub(1)];
    let first = (0..=steps).find(|&i| avail(i)).unwrap_or(0);
    let mut last = first;
    let src = (0..=steps)
        .map(|i| {
            if avail(i) {
                last = i;
            }
            last
        })
        .collect();
    NormTraj { x, u, steps, src }
}

/// Builds the one-step latent predictions of the trajectory rows `rows` (ascending, not
/// necessarily adjacent, at least one) on the tape: row i holds z̃ of row `rows[i]` + 1;
/// returns them and the first component of Ψ(x_{rows[0]}).
fn predictions<T: Real>(t: &mut Tape<T>, nv: &NetVars, tr: &NormTraj, rows: &[usize]) -> (Var, T) {
    let x = t.input_with(rows.len(), 4, |d| {
        for (dst, &r) in d.chunks_exact_mut(4).zip(rows) {
            for (d, &s) in dst.iter_mut().zip(&tr.x[r * 4..r * 4 + 4]) {
                *d = T::from_f64(f64::from(s));
            }
        }
    });
    let u = t.input_with(rows.len(), 1, |d| {
        for (d, &r) in d.iter_mut().zip(rows) {
            *d = T::from_f64(f64::from(tr.u[r]));
        }
    });
    let z = encode(t, nv, x);
    let s0 = t.value(z)[0];
    (koopman_step(t, nv, z, u), s0)
}

/// The signal samples the rule's value at time 0 reads (`rule`'s support, cut at the
/// trajectory's end) and the trajectory rows their one-step predictions come from.
fn rule_rows(rule: &Formula, tr: &NormTraj) -> (RangeInclusive<usize>, Range<usize>) {
    let (first, last) = rule.support();
    let last = usize::try_from(last).unwrap_or(usize::MAX).min(tr.steps);
    let first = usize::try_from(first).unwrap_or(usize::MAX).min(last);
    // The samples standing in never go back in time (sample-and-hold), so the first and last
    // of the support's are its least and greatest.
    let (lo, hi) = (tr.src[first], tr.src[last]);
    // Sample j > 0 is the prediction from row j − 1; sample 0 is Ψ(x_0) of row 0.
    (first..=last, lo.saturating_sub(1)..hi.max(1))
}

/// A mined rule as the logic loss reads it: the formula and its exact sub-gradient, bound
/// once to the signal `s`, with the loss's work vectors (kept between calls).
#[derive(Debug, Clone)]
pub(crate) struct BoundRule {
    formula: Formula,
    exact: CompiledGradient,
    /// The trajectory rows on the tape.
    rows: Vec<usize>,
    /// The signal s the rule is read on.
    signal: Vec<f64>,
    /// ∂L4/∂s.
    grad: Vec<f64>,
    /// ∂L4/∂s per sample that stands in for others (a held sample's gradient is its source's).
    own_grad: Vec<f64>,
}

impl BoundRule {
    /// Binds `formula` to the signal `s`.
    pub(crate) fn new(formula: Formula) -> Result<BoundRule> {
        let exact = CompiledGradient::new(&formula, &["s"], &Params::new())?;
        Ok(BoundRule {
            formula,
            exact,
            rows: Vec::new(),
            signal: Vec::new(),
            grad: Vec::new(),
            own_grad: Vec::new(),
        })
    }
}

/// L4 = ReLU(−ρ) at time 0 of the rule's signal s = (s_0, z̃_1[0], …, z̃_T[0]), and ∂L4/∂s into
/// the rule's `grad`.
fn logic_loss(rule: &mut BoundRule, grad_mode: LogicGradient) -> Result<f64> {
    let n = rule.signal.len();
    let (rho, g) = match grad_mode {
        LogicGradient::Exact => {
            let (rho, g) = rule.exact.gradient(&[&rule.signal], 0, Ties::First)?;
            (rho, std::borrow::Cow::Borrowed(&g[0][..]))
        }
        LogicGradient::Smooth { temperature } => {
            let trace = Trace::new([("s", rule.signal.clone())])?;
            let (rho, mut g) =
                slk_stl::smooth_gradient(&rule.formula, &trace, &Params::new(), temperature, 0)?;
            (rho, std::borrow::Cow::Owned(g.swap_remove(0)))
        }
    };
    rule.grad.clear();
    if rho < 0.0 {
        rule.grad.extend(g.iter().map(|v| -v));
        Ok(-rho)
    } else {
        rule.grad.resize(n, 0.0);
        Ok(0.0)
    }
}

/// Adds `w · L4` of one trajectory to the tape as `w · Σ_k (∂L4/∂s_k) z̃_k[0]` and returns
/// (surrogate node, L4 value).
///
/// The predictions over the rule's rows give the signal's values; no gradient reaches those
/// nodes, so the backward pass skips them. The surrogate is built again from the rows whose
/// sample has a gradient alone: the exact robustness of the mined rule has one such row while
/// it is violated and none while it holds (the smooth one has them all). The rows left out
/// would add zeros to every parameter's gradient, so the gradients are the same bits as with
/// every row on the tape, at the backward cost of one row instead of a hundred.
pub(crate) fn logic_term<T: Real>(
    t: &mut Tape<T>,
    nv: &NetVars,
    tr: &NormTraj,
    rule: &mut BoundRule,
    cfg: &LskConfig,
) -> Result<(Var, f64)> {
    // Only the samples the rule reads at time 0 go on the tape; the others of the signal are
    // placeholders the value and its gradient do not depend on.
    let (samples, rows) = rule_rows(&rule.formula, tr);
    rule.rows.clear();
    rule.rows.extend(rows.clone());
    let (pred, s0) = predictions(t, nv, tr, &rule.rows);
    let d = t.shape(pred).1;
    let p = t.value(pred);
    let own = |j: usize| if j == 0 { s0.to_f64() } else { p[(j - 1 - rows.start) * d].to_f64() };
    rule.signal.clear();
    rule.signal.extend((0..=*samples.end()).map(|i| if samples.contains(&i) { own(tr.src[i]) } else { 0.0 }));
    let l4 = logic_loss(rule, cfg.logic_gradient)?;
    // A held sample's gradient belongs to the sample it copies.
    rule.own_grad.clear();
    rule.own_grad.resize(tr.steps + 1, 0.0);
    for i in samples {
        rule.own_grad[tr.src[i]] += rule.grad[i];
    }
    let w = cfg.logic_weight;
    let weight = |r: usize| T::from_f64(w * rule.own_grad[r + 1]);
    // The rows with a gradient, in the rows' buffer.
    let mut live = core::mem::take(&mut rule.rows);
    live.retain(|&r| weight(r) != T::ZERO);
    if live.is_empty() {
        rule.rows = live;
        return Ok((t.input_with(1, 1, |v| v[0] = T::ZERO), l4));
    }
    let (pred, _) = predictions(t, nv, tr, &live);
    let gleaf = t.input_with(live.len(), d, |dst| {
        dst.iter_mut().for_each(|v| *v = T::ZERO);
        for (k, &r) in live.iter().enumerate() {
            dst[k * d] = weight(r);
        }
    });
    rule.rows = live;
    let prod = t.mul(pred, gleaf);
    Ok((t.sum(prod), l4))
}

/// Mines β̃ and ε̃ from the first latent component of Ψ over the rule window of `trajs`.
/// Lost states are skipped.
pub(crate) fn mine(model: &slk_core::Model, trajs: &[Received], cfg: &LskConfig) -> Result<LatentRule> {
    let d = model.dims().d;
    let (a, b) = (cfg.rule_window.0 as usize, cfg.rule_window.1 as usize);
    let mut z = vec![0f32; d];
    let mut vals = Vec::new();
    for t in trajs {
        for (x, _) in t.states.iter().zip(&t.delivered).skip(a).take(b + 1 - a).filter(|(_, d)| **d) {
            model.encode(&x.map(|v| v as f32), &mut z)?;
            vals.push(f64::from(z[0]));
        }
    }
    if vals.is_empty() {
        return Err(Error::Data("no sample in the rule window to mine the latent rule from".into()));
    }
    let quantile = |v: &mut Vec<f64>, q: f64| {
        v.sort_by(f64::total_cmp);
        v[((v.len() - 1) as f64 * q).round() as usize]
    };
    let beta = quantile(&mut vals.clone(), 0.5);
    let mut dev: Vec<f64> = vals.iter().map(|v| (v - beta).abs()).collect();
    let epsilon = quantile(&mut dev, cfg.quantile);
    let text = format!("always[{a},{b}]((s >= {}) && (s <= {}))", beta - epsilon, beta + epsilon);
    Ok(LatentRule { beta, epsilon, text })
}

/// The trajectories the logic loss sees, on their original time axis.
#[derive(Debug, Clone, Copy)]
pub(crate) struct LogicData<'a> {
    /// Training trajectories (the rule is mined from these).
    pub train: &'a [Received],
    /// Validation trajectories.
    pub validation: &'a [Received],
}

/// The logic loss of one training run: its normalised trajectories, and the rule once mined.
pub(crate) struct LogicLoss<'a> {
    cfg: &'a LskConfig,
    raw_train: &'a [Received],
    train: Vec<NormTraj>,
    val: Vec<NormTraj>,
    rule: Option<(LatentRule, BoundRule)>,
    next: usize,
}

impl<'a> LogicLoss<'a> {
    /// The logic loss of `cfg` over `data`'s train and validation trajectories (`None` when
    /// its weight is 0).
    /// Trajectories of which no state arrived are left out.
    pub(crate) fn new(cfg: &'a LskConfig, data: LogicData<'a>, norm: &Normaliser) -> Option<Self> {
        let keep = |ts: &[Received]| ts.iter().filter(|t| t.any()).map(|t| normalise(t, norm)).collect();
        let train: Vec<NormTraj> = keep(data.train);
        (cfg.logic_weight > 0.0 && !train.is_empty()).then(|| LogicLoss {
            cfg,
            raw_train: data.train,
            train,
            val: keep(data.validation),
            rule: None,
            next: 0,
        })
    }

    /// Mines the rule from the training trajectories with the current `model` at epoch
    /// `mine_after`; true when it did (the loss changes from then on, so earlier epochs are
    /// not comparable).
    pub(crate) fn mine_at(
        &mut self,
        epoch: usize,
        model: impl FnOnce() -> Result<slk_core::Model>,
    ) -> Result<bool> {
        if epoch != self.cfg.mine_after {
            return Ok(false);
        }
        let r = mine(&model()?, self.raw_train, self.cfg)?;
        let f = BoundRule::new(r.formula())?;
        self.rule = Some((r, f));
        Ok(true)
    }

    /// Adds w · L4 of the next training trajectory to `total` (once mined); returns the new
    /// total and the added value.
    pub(crate) fn add(&mut self, t: &mut Tape<f32>, nv: &NetVars, total: Var) -> Result<(Var, f64)> {
        let Some((_, f)) = &mut self.rule else { return Ok((total, 0.0)) };
        let tr = &self.train[self.next % self.train.len()];
        self.next += 1;
        let (surrogate, l4) = logic_term(t, nv, tr, f, self.cfg)?;
        Ok((t.add(total, surrogate), self.cfg.logic_weight * l4))
    }

    /// w × the mean L4 over the validation trajectories (0 before mining); `load` puts the
    /// network on a fresh tape.
    pub(crate) fn validation(
        &mut self,
        t: &mut Tape<f32>,
        mut load: impl FnMut(&mut Tape<f32>) -> NetVars,
    ) -> Result<f64> {
        let Some((_, f)) = &mut self.rule else { return Ok(0.0) };
        let mut l4 = 0.0;
        for tr in &self.val {
            let nv = load(t);
            l4 += logic_term(t, &nv, tr, f, self.cfg)?.1;
        }
        Ok(self.cfg.logic_weight * l4 / self.val.len().max(1) as f64)
    }

    /// The mined rule.
    pub(crate) fn into_rule(self) -> Option<LatentRule> {
        self.rule.map(|(r, _)| r)
    }
}

/// Phase 2 for one target system from the reference model `dsk` and the system's data.
pub fn train_lsk(dsk: &DskOutcome, data: &Dataset, cfg: &LskConfig) -> Result<LskOutcome> {
    let (train, validation) = (complete(&data.train), complete(&data.validation));
    lsk(dsk, data, LogicData { train: &train, validation: &validation }, cfg)
}

/// Phase 2 on data received over the link: the windows from the delivered runs, the logic
/// loss on the received trajectories' original time axis (lost samples held).
pub fn train_lsk_linked(dsk: &DskOutcome, data: &LinkedData, cfg: &LskConfig) -> Result<LskOutcome> {
    let logic = LogicData { train: &data.received_train, validation: &data.received_validation };
    lsk(dsk, &data.dataset, logic, cfg)
}

/// Every trajectory of `trajs` as completely received.
pub(crate) fn complete(trajs: &[Trajectory]) -> Vec<Received> {
    trajs.iter().map(Received::complete).collect()
}

fn lsk(dsk: &DskOutcome, data: &Dataset, logic_data: LogicData<'_>, cfg: &LskConfig) -> Result<LskOutcome> {
    cfg.validate()?;
    let dims = dsk.dims;
    let norm = match cfg.normalisation {
        Normalisation::Reference => dsk.norm.clone(),
        Normalisation::PerSystem => {
            Normaliser::fit(&data.train, cfg.state_scale.resolve(cfg.weights.goal, dims.d, dims.p))?
        }
    };
    let mut store = dsk.store.clone();
    let ids = dsk.ids;
    for id in [ids.a, ids.b] {
        store.get_mut(id).trainable = false;
    }
    let lsk = LskIds::add_identity(&mut store, dims.d);
    let train = Windows::new(&data.train, &norm, cfg.horizon);
    let val = Windows::new(&data.validation, &norm, cfg.horizon);
    if train.is_empty() || val.is_empty() {
        return Err(Error::Data("phase 2 needs training and validation windows".into()));
    }
    let mut rng = Stream::Shuffle { phase: 2 }.rng(cfg.seed);
    let goal = if cfg.weights.goal > 0.0 { Some(crate::goal_gain(&data.scenario, &norm)?) } else { None };
    let net = Net { ids: &ids, lsk: Some(&lsk), dims, norm: &norm, goal };
    let mut logic = LogicLoss::new(cfg, logic_data, &norm);
    let settings = cfg.fit_settings();
    let Fitted { mut history, best_epoch } =
        fit(&settings, &net, &mut store, (&train, &val), &mut logic, &mut rng)?;
    if cfg.koopman_refit {
        refit_koopman(&mut store, &ids, Some(&lsk), dims, &norm, &data.train, REFIT_RIDGE)?;
        let (epochs, first) = (cfg.polish_epochs, history.len());
        let frozen = [lsk.qa, lsk.qb];
        let windows = (&train, &val);
        history.extend(polish(
            &settings, epochs, &frozen, &net, &mut store, windows, &mut logic, &mut rng, first,
        )?);
    }
    let model = net.export(&store)?;
    Ok(LskOutcome { model, store, ids, lsk, rule: logic.and_then(LogicLoss::into_rule), history, best_epoch })
}

/// Robustness of a mined rule on a trajectory's one-step latent predictions by a model.
pub fn rule_robustness(model: &slk_core::Model, rule: &LatentRule, t: &Trajectory) -> Result<f64> {
    let d = model.dims().d;
    let (mut z, mut next) = (vec![0f32; d], vec![0f32; d]);
    let mut s = Vec::with_capacity(t.states.len());
    model.encode(&t.states[0].map(|v| v as f32), &mut z)?;
    s.push(f64::from(z[0]));
    for (x, &u) in t.states.iter().zip(&t.inputs) {
        model.encode(&x.map(|v| v as f32), &mut z)?;
        model.predict(&z, &[u as f32], &mut next)?;
        s.push(f64::from(next[0]));
    }
    let trace = Trace::new([("s", s)])?;
    let r = slk_stl::robustness(&rule.formula(), &trace, &Params::new())?;
    Ok(r[0])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::NetDims;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use slk_sim::{DatasetConfig, Scenario};

    #[test]
    fn lost_samples_hold_the_last_delivered_one_on_the_original_time_axis() {
        let x = [0.0; 4];
        let r = Received {
            states: vec![x; 6],
            inputs: vec![0.0; 5],
            delivered: vec![false, true, false, false, true, true],
        };
        let norm = Normaliser { x_mean: vec![0.0; 4], x_std: vec![1.0; 4], u_scale: vec![1.0] };
        // s_0 needs x_0 (lost), s_{k+1} needs x_k (k < 5): available are s_2 and s_5.
        assert_eq!(normalise(&r, &norm).src, vec![2, 2, 2, 2, 2, 5]);
        let all = Received { delivered: vec![true; 6], ..r };
        assert_eq!(normalise(&all, &norm).src, (0..=5).collect::<Vec<_>>());
    }

    #[test]
    fn logic_term_over_the_rules_support_equals_it_over_the_whole_trajectory() {
        let data = Dataset::generate(
            &Scenario::paper(2).unwrap(),
            &DatasetConfig { trajectories: 3, ..Default::default() },
            4,
        )
        .unwrap();
        let norm = Normaliser::fit(&data.train, crate::StateScale::PerState).unwrap();
        let dims = NetDims { p: 4, q: 1, d: 2, h1: 8 };
        let (mut store, ids) = NetIds::init(dims, &mut ChaCha8Rng::seed_from_u64(9));
        let lsk = LskIds::add_identity(&mut store, 2);
        let full = Received::complete(&data.train[0]);
        let steps = full.inputs.len();
        // Every third state lost, and the first few: held samples cross the support's edges.
        let lossy =
            Received { delivered: (0..=steps).map(|k| k > 3 && k % 3 != 0).collect(), ..full.clone() };
        for (received, text) in [
            (&full, "always[151,251]((s >= 0.9) && (s <= 0.95))"),
            (&lossy, "always[151,251]((s >= 0.9) && (s <= 0.95))"),
            (&full, "eventually[2,6]((s >= 0.9) && (s <= 0.95))"),
            (&full, "always[0,100000](s <= -5)"),
            // Sample 0 held from a later one: no row 0 on the tape.
            (&lossy, "always[0,100000](s <= -5)"),
        ] {
            let tr = normalise(received, &norm);
            let rule = slk_stl::parse(text).unwrap();
            let mut bound = BoundRule::new(rule.clone()).unwrap();
            for logic_gradient in [LogicGradient::Exact, LogicGradient::Smooth { temperature: 20.0 }] {
                let cfg = LskConfig { logic_weight: 0.5, logic_gradient, ..Default::default() };
                // The whole trajectory on the tape, as the term was built before it read the
                // rule's support.
                let mut t = Tape::<f64>::new();
                let nv = ids.load_with(&mut t, &store, Some(&lsk));
                let (pred, s0) = predictions(&mut t, &nv, &tr, &(0..tr.steps).collect::<Vec<_>>());
                let own: Vec<f64> =
                    core::iter::once(s0).chain(t.value(pred).chunks_exact(2).map(|r| r[0])).collect();
                let (l4_all, g) =
                    loss_of(&mut bound, tr.src.iter().map(|&j| own[j]).collect(), logic_gradient);
                let mut g_own = vec![0.0; tr.steps + 1];
                tr.src.iter().zip(&g).for_each(|(&j, &g)| g_own[j] += g);
                let gleaf = t.input_with(tr.steps, 2, |dst| {
                    dst.iter_mut().for_each(|v| *v = 0.0);
                    (0..tr.steps).for_each(|k| dst[k * 2] = 0.5 * g_own[k + 1]);
                });
                let prod = t.mul(pred, gleaf);
                let surrogate = t.sum(prod);
                t.backward(surrogate);
                let leaves = |nv: &NetVars| [nv.enc_w2(), nv.a, nv.b, nv.lsk.unwrap().0];
                let want: Vec<Vec<f64>> = leaves(&nv).iter().map(|&v| t.grad(v).to_vec()).collect();

                let mut t = Tape::<f64>::new();
                let nv = ids.load_with(&mut t, &store, Some(&lsk));
                let (surrogate, l4) =
                    logic_term(&mut t, &nv, &tr, &mut BoundRule::new(rule.clone()).unwrap(), &cfg).unwrap();
                assert_eq!(l4.to_bits(), l4_all.to_bits(), "{text}: L4 {l4} vs {l4_all}");
                assert!(l4 > 0.0, "{text}: the rule must be violated for this test");
                t.backward(surrogate);
                for (leaf, want) in leaves(&nv).iter().zip(&want) {
                    for (got, want) in t.grad(*leaf).iter().zip(want) {
                        assert!((got - want).abs() <= 1e-12 * (1.0 + want.abs()), "{text}: {got} vs {want}");
                    }
                }
                assert!(want.iter().flatten().any(|g| *g != 0.0), "{text}: no gradient");
            }
        }
    }

    /// [`logic_loss`] of the signal `s`: L4 and ∂L4/∂s.
    fn loss_of(rule: &mut BoundRule, s: Vec<f64>, mode: LogicGradient) -> (f64, Vec<f64>) {
        rule.signal = s;
        let l4 = logic_loss(rule, mode).unwrap();
        (l4, rule.grad.clone())
    }

    /// The logic term as it was built before it kept only the rows with a gradient: every row
    /// of the rule's support on the tape.
    fn logic_term_every_row(
        t: &mut Tape<f32>,
        nv: &NetVars,
        tr: &NormTraj,
        rule: &mut BoundRule,
        cfg: &LskConfig,
    ) -> Var {
        let (samples, rows) = rule_rows(&rule.formula, tr);
        let (pred, s0) = predictions(t, nv, tr, &rows.clone().collect::<Vec<_>>());
        let d = t.shape(pred).1;
        let p = t.value(pred);
        let own = |j: usize| if j == 0 { f64::from(s0) } else { f64::from(p[(j - 1 - rows.start) * d]) };
        let s =
            (0..=*samples.end()).map(|i| if samples.contains(&i) { own(tr.src[i]) } else { 0.0 }).collect();
        let (_, g) = loss_of(rule, s, cfg.logic_gradient);
        let mut g_own = vec![0.0; tr.steps + 1];
        for i in samples {
            g_own[tr.src[i]] += g[i];
        }
        let gleaf = t.input_with(rows.len(), d, |dst| {
            dst.iter_mut().for_each(|v| *v = 0.0);
            for (k, r) in rows.clone().enumerate() {
                dst[k * d] = (cfg.logic_weight * g_own[r + 1]) as f32;
            }
        });
        let prod = t.mul(pred, gleaf);
        t.sum(prod)
    }

    #[test]
    fn the_logic_terms_rows_with_a_gradient_give_the_gradients_of_every_row_bit_for_bit() {
        let data = Dataset::generate(
            &Scenario::paper(3).unwrap(),
            &DatasetConfig { trajectories: 3, ..Default::default() },
            7,
        )
        .unwrap();
        let norm = Normaliser::fit(&data.train, crate::StateScale::PerState).unwrap();
        // The default widths (d = 4, h1 = 32), so the AVX2 kernels run where the core has them.
        let dims = NetDims { p: 4, q: 1, d: 4, h1: 32 };
        let (mut store, ids) = NetIds::init(dims, &mut ChaCha8Rng::seed_from_u64(3));
        let lsk = LskIds::add_identity(&mut store, 4);
        let full = Received::complete(&data.train[1]);
        let steps = full.inputs.len();
        let lossy = Received { delivered: (0..=steps).map(|k| k % 4 != 1).collect(), ..full.clone() };
        let mut live_rows = 0;
        for received in [&full, &lossy] {
            let tr = normalise(received, &norm);
            // Violated by the initial predictions (one live row, or all with the smooth
            // gradient), and one that holds (none).
            for text in ["always[151,251]((s >= 0.9) && (s <= 0.95))", "always[151,251](s >= -10)"] {
                let rule = slk_stl::parse(text).unwrap();
                for logic_gradient in [LogicGradient::Exact, LogicGradient::Smooth { temperature: 20.0 }] {
                    let cfg = LskConfig { logic_weight: 0.5, logic_gradient, ..Default::default() };
                    let grads = |every_row: bool| {
                        let (mut store, mut t) = (store.clone(), Tape::<f32>::new());
                        let nv = ids.load_with(&mut t, &store, Some(&lsk));
                        let mut bound = BoundRule::new(rule.clone()).unwrap();
                        let surrogate = if every_row {
                            logic_term_every_row(&mut t, &nv, &tr, &mut bound, &cfg)
                        } else {
                            logic_term(&mut t, &nv, &tr, &mut bound, &cfg).unwrap().0
                        };
                        let live = t.len();
                        t.backward(surrogate);
                        store.zero_grad();
                        ids.accumulate_with(&t, &nv, &mut store, Some(&lsk));
                        (store.params.iter().map(|p| p.grad.clone()).collect::<Vec<_>>(), live)
                    };
                    let ((want, every_len), (got, len)) = (grads(true), grads(false));
                    live_rows += usize::from(len > every_len);
                    for (w, g) in want.iter().flatten().zip(got.iter().flatten()) {
                        assert!(w.to_bits() == g.to_bits() || (*w == 0.0 && *g == 0.0), "{text}: {g} vs {w}");
                    }
                    let any = want.iter().flatten().any(|g| *g != 0.0);
                    assert_eq!(
                        any,
                        text.contains("0.9"),
                        "{text}: a gradient only where the rule is violated"
                    );
                }
            }
        }
        assert!(live_rows > 0, "some case put rows with a gradient on the tape");
    }

    #[test]
    fn logic_term_gradient_matches_finite_differences_of_the_smooth_logic_loss() {
        let data = Dataset::generate(
            &Scenario::paper(2).unwrap(),
            &DatasetConfig { trajectories: 3, ..Default::default() },
            1,
        )
        .unwrap();
        let norm = Normaliser::fit(&data.train, crate::StateScale::PerState).unwrap();
        let tr = normalise(&Received::complete(&data.train[0]), &norm);
        let dims = NetDims { p: 4, q: 1, d: 2, h1: 8 };
        let (mut store, ids) = NetIds::init(dims, &mut ChaCha8Rng::seed_from_u64(5));
        let lsk = LskIds::add_identity(&mut store, 2);
        // A rule the current predictions violate, so L4 > 0 and has a gradient.
        let rule = slk_stl::parse("always[151,251]((s >= 0.9) && (s <= 0.95))").unwrap();
        let cfg = LskConfig {
            logic_weight: 1.0,
            logic_gradient: LogicGradient::Smooth { temperature: 20.0 },
            ..Default::default()
        };
        let value = |store: &ParamStore| -> f64 {
            let mut t = Tape::<f64>::new();
            let nv = ids.load_with(&mut t, store, Some(&lsk));
            logic_term(&mut t, &nv, &tr, &mut BoundRule::new(rule.clone()).unwrap(), &cfg).unwrap().1
        };
        let mut t = Tape::<f64>::new();
        let nv = ids.load_with(&mut t, &store, Some(&lsk));
        let (surrogate, l4) =
            logic_term(&mut t, &nv, &tr, &mut BoundRule::new(rule.clone()).unwrap(), &cfg).unwrap();
        assert!(l4 > 0.0, "the rule must be violated for this test: {l4}");
        t.backward(surrogate);
        let (qa, _) = nv.lsk.unwrap();
        let grads = [(ids.enc_w2, t.grad(nv.enc_w2()).to_vec()), (lsk.qa, t.grad(qa).to_vec())];
        for (id, g) in grads {
            for j in 0..store.get(id).value.len().min(6) {
                let h = 1e-3f32;
                let orig = store.get(id).value[j];
                store.get_mut(id).value[j] = orig + h;
                let up = value(&store);
                store.get_mut(id).value[j] = orig - h;
                let down = value(&store);
                store.get_mut(id).value[j] = orig;
                let fd = (up - down) / (2.0 * f64::from(h));
                assert!(
                    (fd - g[j]).abs() <= 2e-3 * (1.0 + fd.abs()),
                    "{}[{j}]: fd {fd} vs tape {}",
                    store.get(id).name,
                    g[j]
                );
            }
        }
    }
}
