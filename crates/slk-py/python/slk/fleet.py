"""Many plants on one shared cell: how many the semantic loop holds when the channel is shared.

Each seed draws a family of plants around the paper's five, adapts each from the reference
model by phase 2 on its own data, and runs every fleet size, scheduler and loop (d = 2, d = 4,
the full-state floor) over the cell; the capacity curve is the share of plants that hold their
rule against the fleet's size (docs/fleet.md). ::

    import slk.fleet
    curve = slk.fleet.run(quick=True, out="runs/fleet-quick")

    python -m slk.fleet --quick --out runs/fleet-quick --address local   # as Ray tasks

:func:`sweep` runs the same pieces as Ray tasks (one per seed's adaptation, one per run) and
writes the same folder byte for byte, but for ``timings.json``. Ray is an optional extra:
``pip install "slk[ray]"``.
"""

from __future__ import annotations

import argparse
import sys
from os import PathLike
from typing import Any, Callable, Dict, List, Mapping, Optional, Union

from slk import _slk
from slk.experiment import Config

_Path = Union[str, "PathLike[str]"]

Job = Dict[str, Any]
"""One fleet run of a seed: ``{"size": int, "policy": str, "fleet_loop": {...}}``."""


def _given(config: Config) -> Union[Mapping[str, Any], str]:
    return _slk.default_config() if config is None else config


def quick_config() -> str:
    """The ``slk-train fleet --quick`` configuration as TOML text."""
    return _slk.fleet_quick_config()


def run(config: Config = None, out: Optional[_Path] = None, quick: bool = False, threads: int = 0) -> List[Dict[str, Any]]:
    """The fleet experiment in this process (the GIL released) into the folder ``out`` (new or
    empty; default ``runs/fleet-<UTC time>``), as ``slk-train fleet`` writes it. ``config`` is
    None for the default, a dict of the TOML fields or TOML text; ``quick=True`` the small
    run. Returns capacity.json: one dict per loop and scheduler with the share held at each
    size (``held``), its lowest seed (``held_min``) and the ``capacity``."""
    return _slk.fleet(config, out, quick, threads)


def jobs(config: Config = None) -> List[Job]:
    """Every run of one seed, in report order."""
    return _slk.fleet_jobs(config)


def adapt(config: Config, seed: int, threads: int = 0) -> str:
    """Seed ``seed``'s family, every plant adapted by phase 2 (the GIL released), as JSON text
    for :func:`run_job`."""
    return _slk.fleet_adapt(_given(config), seed, threads)


def run_job(config: Config, adapted: str, job: Mapping[str, Any]) -> str:
    """One fleet run of ``job`` on an adapted fleet (the GIL released), as JSON text."""
    return _slk.fleet_run_job(_given(config), adapted, job)


def assemble(config: Config, adapted: List[str], runs: List[str], out: _Path) -> List[Dict[str, Any]]:
    """Writes the fleet folder ``out`` (new or empty) from every seed's adapted fleet and every
    run; returns capacity.json."""
    return _slk.fleet_assemble(_given(config), list(adapted), list(runs), out)


def _adapt_task(config: Union[Mapping[str, Any], str], seed: int) -> str:
    """One seed's adaptation on a worker (one thread: the task has one CPU)."""
    return adapt(config, seed, 1)


def _config_seeds(config: Union[Mapping[str, Any], str]) -> List[int]:
    import json

    return [int(s) for s in json.loads(_slk.fleet_seeds(config))]


def sweep(
    config: Config,
    out: _Path,
    on_run: Optional[Callable[[int, Job, int, int], None]] = None,
) -> List[Dict[str, Any]]:
    """The fleet experiment as Ray tasks (``ray.init`` must have been called): one task adapts
    each seed's fleet, one task computes each (seed, size, scheduler, loop) run from it; the
    folder ``out`` is written as :func:`run` writes it, but without timings.json.
    ``on_run(seed, job, done, total)`` is told of each finished run."""
    import ray

    cfg = _given(config)
    seeds = _config_seeds(cfg)
    adapt_task = ray.remote(num_cpus=1)(_adapt_task)
    run_task = ray.remote(num_cpus=1)(run_job)
    adapted_refs = {s: adapt_task.remote(cfg, s) for s in seeds}
    todo = jobs(cfg)
    pending = {}
    for s in seeds:
        for j in todo:
            pending[run_task.remote(cfg, adapted_refs[s], j)] = (s, j)
    total, done, runs = len(pending), 0, []
    while pending:
        ready, _ = ray.wait(list(pending), num_returns=1)
        seed, job = pending.pop(ready[0])
        runs.append(ray.get(ready[0]))
        done += 1
        if on_run is not None:
            on_run(seed, job, done, total)
    adapted = [ray.get(adapted_refs[s]) for s in seeds]
    return assemble(cfg, adapted, runs, out)


def main(argv: Optional[List[str]] = None) -> int:
    """The command line: ``python -m slk.fleet [CONFIG] --out DIR [--quick] [--address A]``."""
    p = argparse.ArgumentParser(prog="python -m slk.fleet", description=__doc__.split("\n\n")[0])
    p.add_argument("config", nargs="?", help="config TOML (default: the default config)")
    p.add_argument("--quick", action="store_true", help="the quick fleet (sizes 4 and 8, one seed)")
    p.add_argument("--out", required=True, help="folder to write (new or empty)")
    p.add_argument("--address", default=None,
                   help="run as Ray tasks on this cluster ('local' starts one here); default: this process")
    p.add_argument("--num-cpus", type=int, default=None, help="CPUs of a local cluster")
    args = p.parse_args(argv)
    if args.config and args.quick:
        p.error("give a config file or --quick, not both")
    config: Config
    if args.quick:
        config = quick_config()
    elif args.config:
        with open(args.config, encoding="utf-8") as f:
            config = f.read()
    else:
        config = None
    try:
        if args.address is None:
            run(config, args.out)
        else:
            import ray

            if args.address == "local":
                ray.init(num_cpus=args.num_cpus)
            else:
                ray.init(address=args.address)
            try:
                sweep(config, args.out, lambda s, j, d, t: print(
                    f"slk.fleet: {d}/{t} seed {s} N={j['size']} {j['policy']}", file=sys.stderr, flush=True))
            finally:
                ray.shutdown()
    except _slk.SlkError as e:
        print(f"slk.fleet: error: {e}", file=sys.stderr)
        return 2
    print(f"slk.fleet: wrote {args.out}", file=sys.stderr)
    return 0


__all__ = ["Job", "adapt", "assemble", "jobs", "quick_config", "run", "run_job", "sweep"]

if __name__ == "__main__":
    sys.exit(main())
