#!/usr/bin/env python3
"""Writes benches/README.md from criterion's output of the last `cargo bench -p slk-benches`.

    cargo bench -p slk-benches -- --warm-up-time 1 --measurement-time 4
    python3 scripts/bench_readme.py            # reads target/criterion/, writes benches/README.md

Every figure is criterion's median (its `new/estimates.json`) with the throughput the benchmark
declares; the command beside each reproduces it alone. What each benchmark measures is said
once, below, by its group and function name.
"""
import glob
import json
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.join(HERE, "..")
CRITERION = os.path.join(ROOT, "target", "criterion")
OUT = os.path.join(ROOT, "benches", "README.md")

GROUPS = [
    ("sim", "slk-sim: the cart-pole"),
    ("channel", "slk-channel: the link"),
    ("core", "slk-core: the deployable model"),
    ("mpc", "slk-core: the MPC (one step; `step…_d{d}/{N}`: latent dimension d, horizon N)"),
    ("stl", "slk-stl: temporal logic"),
    ("train", "slk-model: training"),
    ("fleet", "slk-loop: a fleet of 1,000 plants on one shared cell"),
]

# (group, function) -> what it measures; the parameter (after the last '/') is named in the text.
WHAT = {
    ("sim", "rk4_step"): "one RK4 sampling period of system 1 from a near-upright state (independent steps)",
    ("sim", "rk4_step_swinging"): "the same from θ = 2.5 rad (trigonometric range reduction taken)",
    ("sim", "rk4_chain_251"): "251 dependent steps under the LQR law, no noise (latency-bound, as in an episode)",
    ("sim", "trajectory_252"): "one rule-following episode: LQR, exploration and process noise, recording",
    ("channel", "slot_iid"): "one slot: Exp(1) gain draw, SNR, capacity, outage decision",
    ("channel", "slot_gauss_markov"): "the same with a Gauss–Markov H (two normal draws)",
    ("channel", "transmit_4_values"): "quantise a 4-value payload, slot, ledger entry",
    ("core", "encode_predict_decode"): "Ψ(x), one latent step, Ψ⁻¹(z); p = 4, h1 = 32, d = the parameter",
    ("core", "rollout_50"): "50 dependent latent steps, d = the parameter",
    ("mpc", "step_qp"): "Clarabel's interior point on the sparse QP every step",
    ("mpc", "step_condensed_qp"): "Clarabel on the condensed (inputs-only) QP every step",
    ("mpc", "step_unconstrained_fast"): "the unconstrained optimum when it meets the bound, else the sparse QP",
    ("mpc", "step"): "the default: the exact fast path (dual active set on the input bounds), Clarabel for the rest",
    ("stl", "always_w1000"): "`always[0,1000](s > 0)` over the parameter's samples",
    ("stl", "monitor_paper_rule"): "the online monitor of the paper's rule, per pushed sample",
    ("stl", "gradient_paper_rule"): "the paper's rule's value at 0 and its sub-gradient on 252 samples (the logic loss's call)",
    ("stl", "paper_rule"): "robustness of `always[151,251]((p >= 1.8) && (p <= 2.2))` at every index",
    ("stl", "nested_w100"): "`always[0,100](eventually[0,100](s > 0))` at every index",
    ("stl", "nested_w1000"): "`always[0,1000](eventually[0,1000](s > 0))` at every index",
    ("stl", "naive_nested_w100"): "the same as `nested_w100` by the naive O(n·w) definition (the oracle)",
    ("stl", "naive_nested_w1000"): "the same as `nested_w1000` by the naive definition",
    ("train", "epoch_25k"): "one phase-1 epoch of 25,100 windows in order, batch 256, d = the parameter, one core, with Adam",
    ("train", "epoch_25k_shuffled"): "the same in a shuffled order, as a fit visits them",
    ("train", "epoch_25k_shuffled_batch64"): "the same with the default preset's batches of 64",
    ("train", "individual_fit_6_epochs"): "an individual model's fit of six epochs, batch 256, five with the logic loss",
    ("fleet", "period_1000"): "one sampling period of 1,000 plants (uplink frame, every controller, downlink frame, actuators, plants); the parameter is the controller",
}


def fmt_time(ns):
    for unit, scale in (("s", 1e9), ("ms", 1e6), ("µs", 1e3)):
        if ns >= scale:
            return f"{ns / scale:.3g} {unit}"
    return f"{ns:.3g} ns"


def fmt_rate(ns, throughput):
    if not throughput:
        return ""
    kind, n = next(iter(throughput.items()))
    per_s = n / (ns * 1e-9)
    unit = "elem" if kind == "Elements" else "B"
    for suffix, scale in (("G", 1e9), ("M", 1e6), ("k", 1e3)):
        if per_s >= scale:
            return f"{per_s / scale:.3g} {suffix} {unit}/s"
    return f"{per_s:.3g} {unit}/s"


def collect():
    out = []
    for bench in glob.glob(os.path.join(CRITERION, "**", "new", "benchmark.json"), recursive=True):
        est = os.path.join(os.path.dirname(bench), "estimates.json")
        if not os.path.exists(est):
            continue
        with open(bench) as fh:
            b = json.load(fh)
        with open(est) as fh:
            e = json.load(fh)
        out.append({
            "group": b["group_id"],
            "function": b.get("function_id") or "",
            "param": b.get("value_str") or "",
            "id": b["full_id"],
            "median_ns": e["median"]["point_estimate"],
            "throughput": b.get("throughput"),
        })
    return out


def main():
    rows = collect()
    if not rows:
        sys.exit(f"error: no criterion results under {CRITERION}; run `cargo bench -p slk-benches` first")
    lines = [
        "# Benchmarks",
        "",
        "`cargo bench -p slk-benches` runs every criterion benchmark (one binary, `benches/slk/`);",
        "`python3 scripts/bench_readme.py` then writes this page from criterion's output. The figures",
        "are criterion's medians from `cargo bench -p slk-benches -- --warm-up-time 1 --measurement-time 4`",
        "on the project's 2-core development VM (AMD EPYC, Zen 3, AVX2 and FMA, no performance",
        "counters); the command in each row reproduces that row alone. They are noisy at the ±5 % level",
        "from run to run and the machine drifts by up to 2× between spells, so a change is measured as",
        "a ratio against the code before it, both run alternately (`scripts/bench_against.sh REV FILTER`);",
        "CHANGELOG.md keeps the ratios of the changes that moved them.",
        "",
    ]
    known = {g for g, _ in GROUPS}
    for group, title in GROUPS + [(g, g) for g in sorted({r["group"] for r in rows} - known)]:
        mine = [r for r in rows if r["group"] == group]
        if not mine:
            continue
        lines += [f"## {title}", "", "| benchmark | what | median | rate | reproduce |", "|---|---|---|---|---|"]
        order = [k for k in WHAT if k[0] == group]

        def rank(r):
            fn = r["function"]
            base = (group, fn) if (group, fn) in WHAT else (group, fn.rsplit("_d", 1)[0])
            d = fn.rsplit("_d", 1)[1] if base[1] != fn else ""
            pos = order.index(base) if base in order else len(order)
            return (d, pos, len(r["param"]), r["param"]) if group == "mpc" else (pos, d, len(r["param"]), r["param"])

        for r in sorted(mine, key=rank):
            fn = r["function"]
            what = WHAT.get((group, fn))
            if what is None and "_d" in fn:
                what = WHAT.get((group, fn.rsplit("_d", 1)[0]), "—")
            rid = r["id"]
            cmd = f"`cargo bench -p slk-benches -- '^{rid}$' --warm-up-time 1 --measurement-time 4`"
            lines.append(
                f"| `{rid}` | {what or '—'} | {fmt_time(r['median_ns'])} | {fmt_rate(r['median_ns'], r['throughput'])} | {cmd} |"
            )
        lines.append("")
    with open(OUT + ".tmp", "w") as fh:
        fh.write("\n".join(lines))
    os.replace(OUT + ".tmp", OUT)
    print(f"wrote {len(rows)} benchmarks to {OUT}")


if __name__ == "__main__":
    main()
