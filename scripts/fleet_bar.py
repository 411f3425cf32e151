#!/usr/bin/env python3
"""The fleet figures the docs quote, checked against a folder of the default `slk-train fleet`.

    python3 scripts/fleet_bar.py FLEET_DIR            # fails when a quoted figure drops
    python3 scripts/fleet_bar.py FLEET_DIR --write    # writes the folder's figures as the new bar

A figure is, per loop, its best capacity over the schedulers at 95 % and at 90 % of the plants
held, its ceiling (share held with room to spare), and its best share held at N = 48 and 64, read
from the folder's `capacity.json` (docs/fleet.md). A capacity may not fall below the bar's; a
share may not fall by more than the tolerance.
"""
import json
import os
import sys

TOLERANCE = 0.03
HERE = os.path.dirname(os.path.abspath(__file__))
BAR = os.path.join(HERE, "..", "docs", "fleet-bar.json")
SIZES = [48, 64]


def loop_name(l):
    return (f"d{l['latent_dim']} " if l.get("latent_dim") else "full-state ") + l["controller"]


def figures(run):
    with open(os.path.join(run, "capacity.json")) as fh:
        rows = json.load(fh)
    with open(os.path.join(run, "fleet.json")) as fh:
        sizes = json.load(fh)["config"]["sizes"]
    out = {}
    for r in rows:
        name = loop_name(r["fleet_loop"])
        f = out.setdefault(name, {"capacity": 0, "capacity_90": 0, "ceiling": 0.0})
        f["capacity"] = max(f["capacity"], r["capacity"])
        f["capacity_90"] = max(f["capacity_90"], r["capacity_loose"])
        f["ceiling"] = max(f["ceiling"], r["ceiling"] or 0.0)
        for n in SIZES:
            if n in sizes:
                key = f"held_at_{n}"
                f[key] = max(f.get(key, 0.0), r["held"][sizes.index(n)])
    return out


def main():
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    have = figures(sys.argv[1])
    if "--write" in sys.argv[2:]:
        rounded = {k: {m: (round(v, 3) if isinstance(v, float) else v) for m, v in f.items()} for k, f in have.items()}
        with open(BAR + ".tmp", "w") as fh:
            json.dump({"tolerance": TOLERANCE, "loops": rounded}, fh, indent=1, sort_keys=True)
            fh.write("\n")
        os.replace(BAR + ".tmp", BAR)
        print(f"wrote the figures of {len(rounded)} loops to {BAR}")
        return
    with open(BAR) as fh:
        bar = json.load(fh)
    failed = 0
    for name, want in bar["loops"].items():
        got = have.get(name, {})
        for k, w in want.items():
            g = got.get(k)
            if k.startswith("capacity"):
                ok = g is not None and g >= w
            else:
                ok = g is not None and g >= w - bar["tolerance"]
            if not ok:
                failed += 1
                print(f"DROPPED {name} {k}: {'missing' if g is None else g} < {w}")
    if failed:
        sys.exit(f"{failed} quoted fleet figure(s) dropped (docs/fleet-bar.json)")
    print(f"fleet bar holds: {sum(len(v) for v in bar['loops'].values())} figures of {len(bar['loops'])} loops")


if __name__ == "__main__":
    main()
