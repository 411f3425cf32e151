"""The experiment's units through Ray on a local cluster give the binary's run folder: the same
``units/``, report and models byte for byte; an interrupted sweep resumes to the same files."""

import filecmp
import os
import subprocess
from pathlib import Path

import pytest

import slk
import slk.experiment as ex
from conftest import ROOT, rust_binary

# CI installs the `ray` extra and sets SLK_REQUIRE_OPTIONAL=1, so there this cannot skip.
if os.environ.get("SLK_REQUIRE_OPTIONAL") == "1":
    import ray
else:
    ray = pytest.importorskip("ray")

import slk.sweep  # noqa: E402  (needs ray only when sweeping)


def differing(a: Path, b: Path) -> list:
    """Files under only one of `a` and `b`, and those under both whose bytes differ."""
    def names(root: Path) -> set:
        return {p.relative_to(root) for p in root.rglob("*") if p.is_file()}

    na, nb = names(a), names(b)
    one_side = sorted(str(p) for p in na ^ nb)
    return one_side + sorted(str(p) for p in na & nb if not filecmp.cmp(a / p, b / p, shallow=False))


@pytest.fixture(scope="module")
def binary_quick_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("bin") / "run"
    subprocess.run(
        rust_binary("SLK_TRAIN_BIN", ["-p", "slk-train", "--bin", "slk-train"])
        + ["--quick", "--out", str(out), "--quiet"],
        cwd=ROOT, check=True, stdout=subprocess.DEVNULL,
    )
    return out


@pytest.fixture(scope="module")
def local_cluster():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


def test_quick_units_through_ray_equal_the_binarys_byte_for_byte(binary_quick_run, local_cluster, tmp_path) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "ray"
    told = []
    report = slk.sweep.sweep(slk.quick_config(), out, on_unit=lambda u, d, t: told.append((d, t)))
    assert told == [(1, 2), (2, 2)]
    assert sorted(p.name for p in (out / "units").iterdir()) == \
        sorted(p.name for p in (binary_quick_run / "units").iterdir())
    for sub in ("units", "models"):
        assert differing(binary_quick_run / sub, out / sub) == [], sub
    for name in ("report.md", "report.json", "config.toml", "episodes.mcap"):
        assert filecmp.cmp(binary_quick_run / name, out / name, shallow=False), name
    assert report == slk.experiment.assemble(slk.quick_config(), [], out)  # re-assembling is idempotent

    # Interrupted: one unit's file is lost (and a writer's temporary left); --resume recomputes
    # only that unit and the folder is the same again.
    lost = sorted((out / "units").iterdir())[1]
    lost.unlink()
    (out / "units" / ".x.json.tmp1").write_text("{")
    told.clear()
    slk.sweep.sweep(slk.quick_config(), out, resume=True, on_unit=lambda u, d, t: told.append((d, t)))
    assert told == [(1, 1)]
    assert differing(binary_quick_run / "units", out / "units") == []
    assert filecmp.cmp(binary_quick_run / "report.md", out / "report.md", shallow=False)


def test_units_run_one_by_one_and_assembled_equal_the_binarys(binary_quick_run, tmp_path) -> None:  # type: ignore[no-untyped-def]
    cfg = slk.quick_config()
    units = ex.units(cfg)
    assert [u["seed"] for u in units] == [0, 0] and {u["goal"] for u in units} == {0.0, 10.0}
    results = [ex.run_unit(cfg, u) for u in reversed(units)]
    out = tmp_path / "run"
    ex.assemble(cfg, results, out)
    assert differing(binary_quick_run / "units", out / "units") == []
    assert filecmp.cmp(binary_quick_run / "report.md", out / "report.md", shallow=False)


def test_bad_units_and_results_raise_named_errors(tmp_path) -> None:  # type: ignore[no-untyped-def]
    cfg = slk.quick_config()
    with pytest.raises(slk.InvalidValue, match="not one of the config's units"):
        ex.run_unit(cfg, {"latent_dim": 7, "snr_db": 15.0, "seed": 0, "goal": 0.0})
    with pytest.raises(slk.InvalidValue, match="unit"):
        ex.run_unit(cfg, {"latent_dim": 2})
    with pytest.raises(slk.InvalidValue, match="unit result"):
        ex.assemble(cfg, ["{not json"], tmp_path / "a")
    with pytest.raises(slk.InvalidValue, match="units/"):
        ex.assemble(cfg, [], tmp_path / "b")  # nothing computed: the first missing unit is named
    with pytest.raises(slk.InvalidValue, match="config"):
        ex.units({"latent_dims": []})
