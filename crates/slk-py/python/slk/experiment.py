"""The experiment's units one by one: run them anywhere, assemble the binary's run folder.

A unit is one cell of the grid (latent dimension, SNR, seed, L5 weight); units are independent
and seeded, so they may run in any order on any machine and give the same bits. ::

    import slk.experiment as ex
    cfg = slk.quick_config()
    results = [ex.run_unit(cfg, u) for u in ex.units(cfg)]
    report = ex.assemble(cfg, results, "runs/mine")

:mod:`slk.sweep` runs the units as Ray tasks.
"""

from __future__ import annotations

from os import PathLike
from typing import Any, Dict, List, Mapping, Optional, Sequence, Union

from slk import _slk

Config = Union[None, Mapping[str, Any], str]
"""None for the default config, a dict of its TOML fields, or TOML text."""

Unit = Dict[str, Any]
"""One unit: ``{"latent_dim": int, "snr_db": float, "seed": int, "goal": float}``."""

_Path = Union[str, "PathLike[str]"]


def _given(config: Config) -> Union[Mapping[str, Any], str]:
    return _slk.default_config() if config is None else config


def units(config: Config = None) -> List[Unit]:
    """Every unit of ``config``'s grid, in report order."""
    return _slk.experiment_units(config)


def run_unit(config: Config, unit: Mapping[str, Any], models: Optional[_Path] = None) -> str:
    """Computes one unit (the GIL released) and returns its result as the JSON text the binary
    writes to ``units/``; ``models``, when given, is a folder that receives the unit's trained
    ``.slk`` files in a sub-folder named after the unit."""
    return _slk.experiment_run_unit(_given(config), unit, models)


def prepare(config: Config, out: _Path, resume: bool = False) -> List[Unit]:
    """Creates the run folder ``out`` (with ``resume``, checks that its config equals
    ``config``) and returns the units still to compute."""
    return _slk.experiment_prepare(_given(config), out, resume)


def save_unit(out: _Path, result: Union[str, Mapping[str, Any]]) -> None:
    """Writes one unit's result atomically into the run folder ``out``."""
    _slk.experiment_save_unit(out, result)


def assemble(
    config: Config, results: Sequence[Union[str, Mapping[str, Any]]], out: _Path
) -> Dict[str, Any]:
    """Writes ``results`` into the run folder ``out`` (created when new), then the report,
    plots and MCAP log from every unit's file as the binary does; returns report.json as a
    dict. Every unit must be in ``results`` or already in ``out``."""
    return _slk.experiment_assemble(_given(config), list(results), out)


__all__ = ["Config", "Unit", "assemble", "prepare", "run_unit", "save_unit", "units"]
