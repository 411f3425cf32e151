//! slk-train: one phase-1 training epoch of 25,100 transitions (100 trajectories), batch 256,
//! in order and (d = 4) in a shuffled order as a fit visits them, and (d = 4, shuffled) in the
//! default preset's batches of 64; an individual model's fit of six epochs, batch 256, five of
//! them with the logic loss on.

use criterion::{BenchmarkId, Criterion, Throughput};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use slk_autodiff::optim::Adam;
use slk_model::train::{DskConfig, EpochScratch, LskConfig, Windows};
use slk_model::{NetDims, NetIds, Normaliser, StateScale};
use slk_sim::{Dataset, DatasetConfig, Scenario};

pub fn bench(c: &mut Criterion) {
    let data = Dataset::generate(&Scenario::paper(1).unwrap(), &DatasetConfig::default(), 0).unwrap();
    let all: Vec<_> = data.all().cloned().collect();
    let norm = Normaliser::fit(&all, StateScale::PerState).unwrap();
    let windows = Windows::new(&all, &norm, 1);
    let mut g = c.benchmark_group("train");
    g.sample_size(10);
    g.throughput(Throughput::Elements(windows.len() as u64));
    // In order, and (d = 4) as a fit visits them: one shuffled order (the shuffle not timed).
    let mut shuffled: Vec<usize> = (0..windows.len()).collect();
    shuffled.shuffle(&mut ChaCha8Rng::seed_from_u64(1));
    for (name, d, order, batch_size) in [
        ("epoch_25k", 2usize, None, 256),
        ("epoch_25k", 4, None, 256),
        ("epoch_25k_shuffled", 4, Some(&shuffled[..]), 256),
        ("epoch_25k_shuffled_batch64", 4, Some(&shuffled[..]), 64),
    ] {
        let cfg = DskConfig { latent_dim: d, batch_size, ..Default::default() };
        let (mut store, ids) =
            NetIds::init(NetDims { p: 4, q: 1, d, h1: 32 }, &mut ChaCha8Rng::seed_from_u64(0));
        let mut adam = Adam::new(cfg.adam);
        let mut scratch = EpochScratch::default();
        g.bench_function(BenchmarkId::new(name, d), |b| {
            b.iter(|| {
                slk_model::train::train_epoch(
                    &cfg,
                    &windows,
                    order,
                    &mut store,
                    &ids,
                    &mut adam,
                    &norm,
                    &mut scratch,
                )
                .unwrap()
            })
        });
    }
    // The rule mined after the first epoch, so five of the six epochs carry the logic term;
    // no refit or polish, so the fit is its epochs.
    let cfg = DskConfig {
        latent_dim: 4,
        batch_size: 256,
        max_epochs: 6,
        koopman_refit: false,
        polish_epochs: 0,
        ..Default::default()
    };
    let logic = LskConfig { mine_after: 1, batch_size: 256, ..Default::default() };
    g.throughput(Throughput::Elements(6 * windows.len() as u64));
    g.bench_function(BenchmarkId::new("individual_fit_6_epochs", 4), |b| {
        b.iter(|| slk_model::train::train_individual(&cfg, &logic, &data).unwrap())
    });
    g.finish();
}
