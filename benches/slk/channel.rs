//! Link: one slot (fading draw and outage decision), i.i.d. and correlated, and one transmission.

use std::hint::black_box;

use criterion::{Criterion, Throughput};
use slk_channel::{Direction, Fading, Link, LinkParams};

pub fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("channel");
    g.throughput(Throughput::Elements(1));
    for (name, fading) in [("slot_iid", Fading::Iid), ("slot_gauss_markov", Fading::GaussMarkov { rho: 0.9 })]
    {
        let mut link = Link::new(LinkParams { fading, ..LinkParams::with_snr_db(15.0) }, 1).unwrap();
        g.bench_function(name, |b| b.iter(|| link.next_slot(black_box(Direction::Uplink)).delivered));
    }
    let mut link = Link::new(LinkParams::with_snr_db(15.0), 1).unwrap();
    g.bench_function("transmit_4_values", |b| {
        b.iter(|| {
            let mut x = black_box([0.1, 0.2, 0.3, 0.4]);
            link.transmit(Direction::Uplink, &mut x).delivered
        })
    });
    g.finish();
}
