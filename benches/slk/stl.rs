//! slk-stl: robustness at every time index on long traces, against a naive O(n·w) baseline.

use std::hint::black_box;

use criterion::{BenchmarkId, Criterion, Throughput};
use slk_stl::{CompiledGradient, Monitor, Params, Ties, Trace, parse, robustness};

fn signal(n: usize) -> Vec<f64> {
    // A deterministic, wiggly signal around 2.0 (so the rule's predicates change sign).
    (0..n).map(|k| 2.0 + 0.5 * ((k as f64) * 0.013).sin() + 0.1 * ((k as f64) * 0.41).cos()).collect()
}

/// The naive evaluation of always[0,w](eventually[0,w](s > 0)): every window scanned.
fn naive_nested(s: &[f64], w: usize) -> Vec<f64> {
    let n = s.len();
    let ev: Vec<f64> =
        (0..n).map(|k| s[k..(k + w + 1).min(n)].iter().fold(f64::NEG_INFINITY, |m, &v| m.max(v))).collect();
    (0..n).map(|k| ev[k..(k + w + 1).min(n)].iter().fold(f64::INFINITY, |m, &v| m.min(v))).collect()
}

pub fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("stl");
    g.sample_size(10);
    let rule = parse("always[151,251]((p >= 1.8) && (p <= 2.2))").unwrap();
    {
        // The comparison point of the issue: always[0,1000] over 10^6 samples.
        let n = 1_000_000;
        let f = parse("always[0,1000](s > 0)").unwrap();
        let t = Trace::new([("s", signal(n).into_iter().map(|v| v - 2.0).collect())]).unwrap();
        g.throughput(Throughput::Elements(n as u64));
        g.bench_with_input(BenchmarkId::new("always_w1000", n), &t, |b, t| {
            b.iter(|| robustness(black_box(&f), t, &Params::new()).unwrap())
        });
    }
    {
        // The online monitor on the paper's rule: per pushed sample.
        let n = 100_000;
        let p = signal(n);
        g.throughput(Throughput::Elements(n as u64));
        g.bench_function(BenchmarkId::new("monitor_paper_rule", n), |b| {
            b.iter(|| {
                let mut m = Monitor::new(&rule, &["p"], &Params::new()).unwrap();
                for v in &p {
                    m.push(std::slice::from_ref(v)).unwrap();
                }
                m.finish().len()
            })
        });
    }
    {
        // The logic loss's call in slk-train, once per training step: the mined rule's value at
        // time 0 and its sub-gradient on a 252-sample signal (the rule reads samples 151-251).
        let s = signal(252);
        let mut bound = CompiledGradient::new(&rule, &["p"], &Params::new()).unwrap();
        g.throughput(Throughput::Elements(1));
        g.bench_function(BenchmarkId::new("gradient_paper_rule", 252), |b| {
            b.iter(|| bound.gradient(&[black_box(&s)], 0, Ties::First).unwrap().0)
        });
    }
    for n in [1_000usize, 100_000, 1_000_000] {
        let t = Trace::new([("p", signal(n))]).unwrap();
        // Throughput in samples per temporal operator (one here).
        g.throughput(Throughput::Elements(n as u64));
        g.bench_with_input(BenchmarkId::new("paper_rule", n), &t, |b, t| {
            b.iter(|| robustness(black_box(&rule), t, &Params::new()).unwrap())
        });
        for w in [100usize, 1000] {
            let f = parse(&format!("always[0,{w}](eventually[0,{w}](s > 0))")).unwrap();
            let t = Trace::new([("s", signal(n).into_iter().map(|v| v - 2.0).collect())]).unwrap();
            // Two temporal operators, n samples each.
            g.throughput(Throughput::Elements(2 * n as u64));
            g.bench_with_input(BenchmarkId::new(format!("nested_w{w}"), n), &t, |b, t| {
                b.iter(|| robustness(black_box(&f), t, &Params::new()).unwrap())
            });
            if n * w <= 100_000_000 {
                let s: Vec<f64> = t.column("s").unwrap().to_vec();
                g.bench_with_input(BenchmarkId::new(format!("naive_nested_w{w}"), n), &s, |b, s| {
                    b.iter(|| naive_nested(black_box(s), w))
                });
            }
        }
    }
    g.finish();
}
