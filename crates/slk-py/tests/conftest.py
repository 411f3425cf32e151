"""Shared fixtures: the repository root and the Rust reference values."""

import json
import os
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[3]
MODEL = ROOT / "crates" / "slk-core" / "models" / "sensor_d2.slk"


def rust_binary(env: str, cargo_args: list) -> list:
    """The command that runs one of the workspace's binaries: the file `env` names when set
    (scripts/test.sh gives the ones its `cargo test` just built), else `cargo run cargo_args`."""
    path = os.environ.get(env)
    return [path] if path else ["cargo", "run", "--quiet", *cargo_args, "--"]


@pytest.fixture(scope="session")
def rust_reference(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """Values the Rust crates compute (the `parity` example of slk-train)."""
    out = tmp_path_factory.mktemp("parity") / "parity.json"
    subprocess.run(
        rust_binary("SLK_PARITY_BIN", ["-p", "slk-train", "--example", "parity"]) + [str(out)],
        cwd=ROOT,
        check=True,
    )
    return json.loads(out.read_text())


@pytest.fixture(scope="session")
def quick_run(tmp_path_factory: pytest.TempPathFactory):
    """A `--quick` experiment run through slk.train: (report dict, run folder)."""
    import slk

    out = tmp_path_factory.mktemp("quick") / "run"
    return slk.train(quick=True, out=str(out)), out
