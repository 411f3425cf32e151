"""Runs an experiment's units as Ray tasks on whatever cluster ``ray.init`` reaches.

::

    python -m slk.sweep --quick --out runs/quick --address local
    python -m slk.sweep my.toml --out runs/big --address auto --resume

Each finished unit is written into the run folder as it arrives (its models first, then its
``units/`` file, each atomically), so an interrupted sweep resumes with ``--resume`` like the
binary's; at the end the report, plots and MCAP log are written as the binary writes them.
Ray is an optional extra: ``pip install "slk[ray]"``.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path
from typing import Any, Callable, Dict, List, Mapping, Optional, Tuple, Union

from slk import _slk
from slk import experiment

_Files = Dict[str, bytes]


def _unit_task(config: Union[Mapping[str, Any], str], unit: Mapping[str, Any]) -> Tuple[str, _Files]:
    """One unit on a worker: its result JSON and its model files (path under ``models/``)."""
    with tempfile.TemporaryDirectory(prefix="slk-unit-") as tmp:
        result = experiment.run_unit(config, unit, models=tmp)
        files: _Files = {}
        for root, _dirs, names in os.walk(tmp):
            for name in sorted(names):
                path = Path(root) / name
                files[str(path.relative_to(tmp))] = path.read_bytes()
    return result, files


def _write_atomic(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def sweep(
    config: experiment.Config,
    out: Union[str, "os.PathLike[str]"],
    resume: bool = False,
    on_unit: Optional[Callable[[Mapping[str, Any], int, int], None]] = None,
) -> Dict[str, Any]:
    """Runs every unit of ``config`` not yet in ``out`` as a Ray task (``ray.init`` must have
    been called), writes each as it finishes, and returns the assembled report as a dict.
    ``on_unit(unit, done, total)`` is told of each finished unit."""
    import ray

    cfg = _slk.default_config() if config is None else config
    out = Path(out)
    todo = experiment.prepare(cfg, out, resume)
    task = ray.remote(num_cpus=1)(_unit_task)
    pending = {task.remote(cfg, u): u for u in todo}
    total, done = len(todo), 0
    while pending:
        ready, _ = ray.wait(list(pending), num_returns=1)
        unit = pending.pop(ready[0])
        result, files = ray.get(ready[0])
        for rel, data in files.items():
            _write_atomic(out / "models" / rel, data)
        experiment.save_unit(out, result)
        done += 1
        if on_unit is not None:
            on_unit(unit, done, total)
    return experiment.assemble(cfg, [], out)


def main(argv: Optional[List[str]] = None) -> int:
    """The command line: ``python -m slk.sweep [CONFIG] --out DIR [--address A] [--resume]``."""
    p = argparse.ArgumentParser(prog="python -m slk.sweep", description=__doc__.split("\n\n")[0])
    p.add_argument("config", nargs="?", help="config TOML (default: the default config)")
    p.add_argument("--quick", action="store_true", help="the quick config (one seed, one depth)")
    p.add_argument("--out", required=True, help="run folder to write")
    p.add_argument("--resume", action="store_true", help="keep the finished units of --out")
    p.add_argument("--address", default="auto", help="Ray cluster address ('local' starts one here)")
    p.add_argument("--num-cpus", type=int, default=None, help="CPUs of a local cluster")
    args = p.parse_args(argv)
    if args.config and args.quick:
        p.error("give a config file or --quick, not both")
    config: experiment.Config
    if args.quick:
        config = _slk.quick_config()
    elif args.config:
        config = Path(args.config).read_text()
    else:
        config = None

    import ray

    if args.address == "local":
        ray.init(num_cpus=args.num_cpus)
    else:
        ray.init(address=args.address)

    def told(unit: Mapping[str, Any], done: int, total: int) -> None:
        print(f"slk.sweep: {done}/{total} d{unit['latent_dim']} snr{unit['snr_db']} "
              f"seed{unit['seed']} goal{unit['goal']}", file=sys.stderr, flush=True)

    try:
        sweep(config, args.out, args.resume, told)
    except _slk.SlkError as e:
        print(f"slk.sweep: error: {e}", file=sys.stderr)
        return 2
    finally:
        ray.shutdown()
    print(f"slk.sweep: wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
