"""The fleet on one shared cell from Python: in one process it writes the binary's folder byte
for byte (but for timings.json), and as Ray tasks on a local cluster the same again."""

import filecmp
import json
import os
import subprocess
from pathlib import Path

import pytest

import slk
import slk.fleet
from conftest import ROOT, rust_binary

# Every file of a fleet folder but timings.json (wall-clock seconds).
FILES = ["config.toml", "fleet.json", "capacity.json", "report.md", "plots/capacity.png"]


def same_files(a: Path, b: Path) -> list:
    return [f for f in FILES if not filecmp.cmp(a / f, b / f, shallow=False)]


@pytest.fixture(scope="module")
def binary_fleet(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("fleet-bin") / "fleet"
    subprocess.run(
        rust_binary("SLK_TRAIN_BIN", ["-p", "slk-train", "--bin", "slk-train"]) + ["fleet", "--quick", "--out", str(out)],
        cwd=ROOT, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    return out


def test_the_quick_fleet_in_process_equals_the_binarys(binary_fleet: Path, tmp_path: Path) -> None:
    out = tmp_path / "fleet"
    curve = slk.fleet.run(quick=True, out=str(out))
    assert same_files(binary_fleet, out) == []
    assert (out / "timings.json").is_file()
    # One row per loop and scheduler, a share per size, each in [0, 1].
    cfg = json.loads((out / "fleet.json").read_text())["config"]
    assert len(curve) == len(cfg["loops"]) * len(cfg["policies"])
    for row in curve:
        assert len(row["held"]) == len(cfg["sizes"])
        assert all(0.0 <= h <= 1.0 for h in row["held"])
        assert row["capacity"] in [0] + cfg["sizes"]


def test_bad_fleet_settings_are_value_errors(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="fleet.sizes"):
        slk.fleet.run({"fleet": {"sizes": []}}, out=str(tmp_path / "a"))
    with pytest.raises(ValueError, match="cell.slots"):
        slk.fleet.run({"fleet": {"options": {"cell": {"slots": 0}}}}, out=str(tmp_path / "b"))
    with pytest.raises(ValueError, match="not both"):
        slk.fleet.run("", out=str(tmp_path / "c"), quick=True)
    # A folder with something in it is refused before any work.
    (tmp_path / "d").mkdir()
    (tmp_path / "d" / "keep.txt").write_text("mine")
    with pytest.raises(OSError, match="not empty"):
        slk.fleet.run(quick=True, out=str(tmp_path / "d"))
    assert (tmp_path / "d" / "keep.txt").read_text() == "mine"


def test_the_quick_fleet_as_ray_tasks_equals_the_binarys(binary_fleet: Path, tmp_path: Path) -> None:
    if os.environ.get("SLK_REQUIRE_OPTIONAL") == "1":
        import ray
    else:
        ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        told = []
        out = tmp_path / "ray"
        slk.fleet.sweep(slk.fleet.quick_config(), out, on_run=lambda s, j, d, t: told.append((d, t)))
    finally:
        ray.shutdown()
    total = len(slk.fleet.jobs(slk.fleet.quick_config()))
    assert [d for d, _ in told] == list(range(1, total + 1))
    assert same_files(binary_fleet, out) == []
    assert not (out / "timings.json").exists()
