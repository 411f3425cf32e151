#!/usr/bin/env python3
"""The control figures the docs quote, checked against a run folder of the default config.

    python3 scripts/control_bar.py RUN_DIR            # fails when a quoted figure drops by > 0.03
    python3 scripts/control_bar.py RUN_DIR --write    # writes the run's figures as the new bar

A figure is a closed-loop score (the config's own loop) as a fraction of the reference, mean over seeds, for one
(d, SNR, L5 weight, method, controller, system) of `docs/control-bar.json`. The check reads the
run's `units/*.json` only, so it works on any finished run folder.
"""
import glob
import json
import os
import sys

TOLERANCE = 0.03
HERE = os.path.dirname(os.path.abspath(__file__))
BAR = os.path.join(HERE, "..", "docs", "control-bar.json")
# The cells the docs quote: (d, SNR dB, L5 weight, method, controller).
QUOTED = [
    (2, 15.0, 10.0, "proposed", "decoded-mpc"),
    (2, 15.0, 10.0, "proposed", "decoded-lqr"),
    (2, 5.0, 10.0, "proposed", "decoded-mpc"),
    (2, 5.0, 10.0, "proposed", "decoded-lqr"),
    (4, 15.0, 10.0, "proposed", "latent-mpc"),
]


def figures(run):
    """(d, snr, goal, method, controller, system) -> mean fraction of the reference over seeds."""
    acc = {}
    files = sorted(glob.glob(os.path.join(run, "units", "*.json")))
    if not files:
        sys.exit(f"error: {run}/units holds no unit files")
    for f in files:
        with open(f) as fh:
            u = json.load(fh)
        un = u["unit"]
        for s in u["systems"]:
            seen = set()
            for c in s["control"]:
                sm = c["summary"]
                # The first row of each (method, controller) is the config's own loop; the
                # others are the report's variants (buffer alone, neither).
                if (c["method"], sm["controller"]) in seen:
                    continue
                seen.add((c["method"], sm["controller"]))
                key = (un["latent_dim"], float(un["snr_db"]), float(un["goal"]), c["method"], sm["controller"], s["system"])
                r = sm["score"] / sm["reference_score"] if sm["reference_score"] > 0 else 0.0
                acc.setdefault(key, []).append(r)
    return {k: sum(v) / len(v) for k, v in acc.items()}


def main():
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    have = figures(sys.argv[1])
    if "--write" in sys.argv[2:]:
        rows = [
            {"d": k[0], "snr_db": k[1], "goal": k[2], "method": k[3], "controller": k[4], "system": k[5], "score": round(v, 3)}
            for k, v in sorted(have.items())
            if k[:5] in QUOTED
        ]
        with open(BAR + ".tmp", "w") as fh:
            json.dump({"tolerance": TOLERANCE, "figures": rows}, fh, indent=1)
            fh.write("\n")
        os.replace(BAR + ".tmp", BAR)
        print(f"wrote {len(rows)} figures to {BAR}")
        return
    with open(BAR) as fh:
        bar = json.load(fh)
    failed = 0
    for row in bar["figures"]:
        key = (row["d"], float(row["snr_db"]), float(row["goal"]), row["method"], row["controller"], row["system"])
        got = have.get(key)
        ok = got is not None and got >= row["score"] - bar["tolerance"]
        if not ok:
            failed += 1
            print(f"DROPPED d={key[0]} {key[1]} dB L5={key[2]} {key[3]} {key[4]} system {key[5]}: "
                  f"{'missing' if got is None else f'{got:.3f}'} < {row['score']:.3f} - {bar['tolerance']}")
    print(f"control bar: {len(bar['figures']) - failed} of {len(bar['figures'])} quoted figures hold")
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
