//! The fleet experiment's report: the capacity curve (share of plants held against the fleet's
//! size) per loop and scheduler, each loop's capacity, and the first screen's answer.

use serde::{Deserialize, Serialize};
use slk_channel::Policy;

use std::path::Path;

use crate::config::Config;
use crate::error::{Error, Result};
use crate::experiment::{FleetLoop, FleetResult, FleetTimings};
use crate::output::{create_dir, write_atomic};

/// Share of plants that must hold for a fleet size to count as held (the capacity's bar).
pub const FLEET_HOLD_BAR: f64 = 0.95;

/// A lower bar, shown beside: the capacity at 90 % of the plants held.
pub const FLEET_LOOSE_BAR: f64 = 0.90;

/// One loop under one scheduler across the fleet sizes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CapacityRow {
    /// The loop.
    pub fleet_loop: FleetLoop,
    /// The scheduler.
    pub policy: Policy,
    /// Share of plants held at each size of the config (mean over seeds).
    pub held: Vec<f64>,
    /// Its lowest share over the seeds at each size.
    pub held_min: Vec<f64>,
    /// Uplink bits per plant and period granted (mean over seeds and sizes).
    pub uplink_bits: f64,
    /// Downlink bits per plant and period granted (mean over seeds and sizes).
    pub downlink_bits: f64,
    /// The largest size up to which every size holds at least [`FLEET_HOLD_BAR`] of its plants
    /// in the seeds' mean (0 when the smallest does not).
    pub capacity: usize,
    /// The same at [`FLEET_LOOSE_BAR`].
    pub capacity_loose: usize,
    /// Share of the largest fleet held in a cell with room for everyone (the loop's ceiling;
    /// mean over seeds), when it was run.
    pub ceiling: Option<f64>,
}

/// The capacity curve of a fleet run, in the config's loop and policy order.
pub fn capacity(result: &FleetResult) -> Vec<CapacityRow> {
    let cfg = &result.config;
    let mut out = Vec::new();
    for &fleet_loop in &cfg.loops {
        for &policy in &cfg.policies {
            let runs: Vec<_> = result
                .runs
                .iter()
                .filter(|r| r.fleet_loop == fleet_loop && r.policy == policy && !r.roomy)
                .collect();
            let roomy: Vec<f64> = result
                .runs
                .iter()
                .filter(|r| r.fleet_loop == fleet_loop && r.roomy)
                .map(|r| r.held as f64 / r.size.max(1) as f64)
                .collect();
            let ceiling = (!roomy.is_empty()).then(|| roomy.iter().sum::<f64>() / roomy.len() as f64);
            let mut held = Vec::new();
            let mut held_min = Vec::new();
            for &size in &cfg.sizes {
                let shares: Vec<f64> =
                    runs.iter().filter(|r| r.size == size).map(|r| r.held as f64 / size as f64).collect();
                let n = shares.len().max(1) as f64;
                held.push(shares.iter().sum::<f64>() / n);
                held_min.push(shares.iter().copied().fold(f64::INFINITY, f64::min).min(1.0));
            }
            let mut sizes: Vec<(usize, f64)> = cfg.sizes.iter().copied().zip(held.iter().copied()).collect();
            sizes.sort_by_key(|s| s.0);
            let capacity_at =
                |bar: f64| sizes.iter().take_while(|(_, h)| *h >= bar).last().map_or(0, |(n, _)| *n);
            let (capacity, capacity_loose) = (capacity_at(FLEET_HOLD_BAR), capacity_at(FLEET_LOOSE_BAR));
            let (mut up, mut down, mut periods) = (0u64, 0u64, 0u64);
            for r in &runs {
                up += r.members.iter().map(|m| m.uplink_bits).sum::<u64>();
                down += r.members.iter().map(|m| m.downlink_bits).sum::<u64>();
                periods += r.size as u64 * (r.slots[2] / cfg.options.cell.slots as u64);
            }
            let per = |b: u64| if periods == 0 { 0.0 } else { b as f64 / periods as f64 };
            out.push(CapacityRow {
                fleet_loop,
                policy,
                held,
                held_min,
                uplink_bits: per(up),
                downlink_bits: per(down),
                capacity,
                capacity_loose,
                ceiling,
            });
        }
    }
    out
}

/// The fleet report in Markdown: the answer, the capacity table, the curve per size and the
/// plants (the same bytes for the same results: no timings).
pub fn fleet_markdown(result: &FleetResult) -> String {
    let rows = capacity(result);
    let mut s = String::new();
    s.push_str("# slk fleet: plants held on one shared cell\n\n");
    s.push_str(&answer(result, &rows));
    s.push_str("\n\n");
    s.push_str(&setup(result));
    s.push_str(&capacity_table(&rows));
    s.push_str(&held_table(result, &rows));
    s.push_str(&plants(result));
    s.push_str("\nWhere the time went (phase 1, each plant's phase 2, the fleet runs) is in timings.json.\n");
    s
}

/// The cell, the codings and the bars the fleet ran with.
fn setup(result: &FleetResult) -> String {
    let cfg = &result.config;
    let cell = &cfg.options.cell;
    let mut s = String::new();
    s.push_str(&format!(
        "Cell: {} slots per uplink frame and per downlink frame every {:.0} ms period, slot {:.0} kHz × {:.3} ms, \
         mean SNR {:.1} dB at {:.0} m (path-loss exponent {}), slots planned for {:.0} % outage, header {} bits. Uplink values \
         coded {}, downlink inputs {}, plans {} (M = {}). A plant holds when its score is at least {:.2} of its \
         own reference (true-model LQR on the exact state over a perfect link); a fleet size holds when at least \
         {:.0} % of its plants do (mean over {} seed(s)). Every controller is learned from the plant's own data \
         that crossed the link; none knows the true plant.\n\n",
        cell.slots,
        100.0,
        cell.slot_bandwidth_hz / 1e3,
        cell.slot_duration_s * 1e3,
        cell.mean_snr_db,
        cell.reference_distance_m,
        cell.path_loss_exponent,
        100.0 * cell.target_outage,
        cell.header_bits,
        quant_name(&cfg.options.uplink),
        if cfg.options.input_bits > 0 {
            format!("{} bits each over ±u_max", cfg.options.input_bits)
        } else {
            "as the uplink's values".to_string()
        },
        match cfg.options.downlink {
            slk_loop::DownlinkPolicy::AfterUplink => "sent only after a delivered uplink, without the start estimate",
            slk_loop::DownlinkPolicy::EveryPeriod => "sent every period, led by the start estimate",
        },
        result.control.packet_inputs,
        cfg.held_share,
        100.0 * FLEET_HOLD_BAR,
        cfg.seeds.len(),
    ));
    s
}

/// Each loop's capacity at both bars, its ceiling and its bits per plant and period.
fn capacity_table(rows: &[CapacityRow]) -> String {
    let mut s = String::new();
    s.push_str(&format!(
        "## Capacity\n\nPlants held: the largest fleet up to which every size holds {:.0} % (and {:.0} %) of its plants. \
         Ceiling: the share of the largest fleet the loop holds in a cell with room for every packet (its models' \
         accuracy, no congestion).\n\n| loop | scheduler | plants held at {:.0} % | at {:.0} % | ceiling | uplink bit/plant/period | downlink bit/plant/period |\n|---|---|---|---|---|---|---|\n",
        100.0 * FLEET_HOLD_BAR,
        100.0 * FLEET_LOOSE_BAR,
        100.0 * FLEET_HOLD_BAR,
        100.0 * FLEET_LOOSE_BAR
    ));
    for r in rows {
        s.push_str(&format!(
            "| {} | {} | {} | {} | {} | {:.1} | {:.1} |\n",
            r.fleet_loop.name(),
            r.policy.name(),
            r.capacity,
            r.capacity_loose,
            r.ceiling.map_or("—".to_string(), |c| format!("{c:.2}")),
            r.uplink_bits,
            r.downlink_bits
        ));
    }
    s
}

/// The share of plants each loop holds at every fleet size.
fn held_table(result: &FleetResult, rows: &[CapacityRow]) -> String {
    let cfg = &result.config;
    let mut s = String::new();
    s.push_str("\n## Share of plants held by fleet size\n\nMean over seeds (lowest seed in brackets).\n\n| loop | scheduler |");
    for n in &cfg.sizes {
        s.push_str(&format!(" N = {n} |"));
    }
    s.push_str("\n|---|---|");
    s.push_str(&"---|".repeat(cfg.sizes.len()));
    s.push('\n');
    for r in rows {
        s.push_str(&format!("| {} | {} |", r.fleet_loop.name(), r.policy.name()));
        for (h, m) in r.held.iter().zip(&r.held_min) {
            s.push_str(&format!(" {h:.2} ({m:.2}) |"));
        }
        s.push('\n');
    }
    s
}

/// Each seed's plants: their SNRs and the phase-2 data each sent.
fn plants(result: &FleetResult) -> String {
    let mut s = String::new();
    s.push_str("\n## The plants\n\n");
    for (seed, plants) in &result.plants {
        let n = plants.len().max(1) as f64;
        let snr: Vec<f64> = plants.iter().map(|p| p.mean_snr_db).collect();
        let lo = snr.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = snr.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let bits = plants.iter().map(|p| p.adapt_bits).sum::<u64>() as f64 / n;
        s.push_str(&format!(
            "- seed {seed}: {} plants, mean SNR {lo:.1} to {hi:.1} dB; each sent {:.1} kbit of phase-2 data\n",
            plants.len(),
            bits / 1e3
        ));
    }
    s
}

/// The first screen's paragraph: each loop's best capacity at both bars beside the floor's,
/// its ceiling, and where the method holds more plants than the floor at one size.
fn answer(result: &FleetResult, rows: &[CapacityRow]) -> String {
    let cfg = &result.config;
    let best = |l: &FleetLoop, loose: bool| {
        rows.iter()
            .filter(|r| &r.fleet_loop == l)
            .max_by_key(|r| if loose { r.capacity_loose } else { r.capacity })
            .map(|r| (if loose { r.capacity_loose } else { r.capacity }, r.policy, r.ceiling))
    };
    let mut s = String::from("**In short.** ");
    let Some(floor) = cfg.loops.iter().find(|l| l.latent_dim.is_none()) else {
        s.push_str("No full-state floor was run; the capacities are in the table.");
        return s;
    };
    let (Some((nf, pf, cf)), Some((nf9, _, _))) = (best(floor, false), best(floor, true)) else { return s };
    s.push_str(&format!(
        "On this cell the full-state floor ({}) holds {nf} plants at {:.0} % held ({} at {:.0} %) with {}",
        floor.name(),
        100.0 * FLEET_HOLD_BAR,
        nf9,
        100.0 * FLEET_LOOSE_BAR,
        pf.name()
    ));
    if let Some(c) = cf {
        s.push_str(&format!(", and {:.0} % of the family with room to spare", 100.0 * c));
    }
    s.push('.');
    let ratio =
        |n: usize, of: usize| if of > 0 { format!("{:.2}×", n as f64 / of as f64) } else { "—".into() };
    for l in cfg.loops.iter().filter(|l| l.latent_dim.is_some()) {
        let (Some((n, p, c)), Some((n9, p9, _))) = (best(l, false), best(l, true)) else { continue };
        s.push_str(&format!(
            " {} holds {n} ({} the floor's) with {}, {n9} at {:.0} % ({}) with {}",
            l.name(),
            ratio(n, nf),
            p.name(),
            100.0 * FLEET_LOOSE_BAR,
            ratio(n9, nf9),
            p9.name()
        ));
        if let Some(c) = c {
            s.push_str(&format!("; with room to spare it holds {:.0} % of the family", 100.0 * c));
        }
        // The size where it holds the largest share more than the floor, the best scheduler of each.
        let share = |l: &FleetLoop, i: usize| {
            rows.iter().filter(|r| &r.fleet_loop == l).map(|r| r.held[i]).fold(0.0, f64::max)
        };
        let gap = |i: usize| share(l, i) - share(floor, i);
        if let Some(i) =
            (0..cfg.sizes.len()).filter(|&i| gap(i) > 1e-9).max_by(|&a, &b| gap(a).total_cmp(&gap(b)))
        {
            s.push_str(&format!(
                "; at N = {} it holds {:.0} % of the plants against the floor's {:.0} %",
                cfg.sizes[i],
                100.0 * share(l, i),
                100.0 * share(floor, i)
            ));
        }
        s.push('.');
    }
    if let Some(top) = cfg.sizes.iter().max()
        && rows.iter().any(|r| r.capacity_loose == *top)
    {
        s.push_str(&format!(
            " A capacity equal to the largest size ({top}) means the curve was not run far enough to find the limit."
        ));
    }
    s
}

fn quant_name(q: &slk_channel::Quantization) -> String {
    match q {
        slk_channel::Quantization::F32 => "as 32-bit floats".into(),
        slk_channel::Quantization::F16 => "as 16-bit floats".into(),
        slk_channel::Quantization::Uniform { bits, lo, hi } => {
            format!("uniformly, {bits} bits over [{lo}, {hi}]")
        }
    }
}

/// Writes a fleet run into `dir`: config.toml, fleet.json (the results), capacity.json (the
/// curve), report.md, timings.json (when given) and, with the `plots` feature,
/// plots/capacity.png. Everything but timings.json is the same bytes for the same results.
pub fn write_fleet(
    dir: &Path,
    cfg: &Config,
    result: &FleetResult,
    timings: Option<&FleetTimings>,
) -> Result<()> {
    write_atomic(&dir.join("config.toml"), cfg.to_toml().as_bytes())?;
    write_atomic(&dir.join("fleet.json"), json(result)?.as_bytes())?;
    write_atomic(&dir.join("capacity.json"), json(&capacity(result))?.as_bytes())?;
    if let Some(t) = timings {
        write_atomic(&dir.join("timings.json"), json(t)?.as_bytes())?;
    }
    write_atomic(&dir.join("report.md"), fleet_markdown(result).as_bytes())?;
    #[cfg(feature = "plots")]
    {
        create_dir(&dir.join("plots"))?;
        crate::output::capacity_plot(&dir.join("plots").join("capacity.png"), result)?;
    }
    #[cfg(not(feature = "plots"))]
    let _ = create_dir;
    Ok(())
}

fn json<T: Serialize>(v: &T) -> Result<String> {
    serde_json::to_string_pretty(v).map_err(|e| Error::Data(format!("fleet results as JSON: {e}")))
}
