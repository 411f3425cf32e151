"""Bad inputs raise the package's exceptions with a message that says what and where."""

import math

import numpy as np
import pytest

import slk
from conftest import MODEL


def test_exception_hierarchy() -> None:
    assert issubclass(slk.InvalidValue, ValueError) and issubclass(slk.InvalidValue, slk.SlkError)
    assert issubclass(slk.FileError, OSError) and issubclass(slk.FileError, slk.SlkError)


def test_wrong_shapes_and_nan() -> None:
    model = slk.Model.load(MODEL)
    with pytest.raises(slk.InvalidValue, match=r"`x` must have shape \(4,\) or \(m, 4\), got \[3\]"):
        model.encode(np.zeros(3))
    with pytest.raises(slk.InvalidValue, match=r"`x` must have shape"):
        model.encode(np.zeros((2, 2, 4)))
    with pytest.raises(ValueError, match=r"non-finite value \(NaN\) at flat index 5"):
        model.encode(np.array([[0.0, 0, 0, 0], [0, np.nan, 0, 0]]))
    with pytest.raises(slk.InvalidValue, match=r"`z` has 2 rows but `u` has 3"):
        model.predict(np.zeros((2, 2)), np.zeros((3, 1)))
    with pytest.raises(slk.InvalidValue, match="must be an array of numbers"):
        model.encode(["a", "b", "c", "d"])
    with pytest.raises(slk.InvalidValue, match=r"`u` must be finite"):
        slk.CartPole(1).step(np.zeros(4), float("inf"))
    with pytest.raises(slk.InvalidValue, match="system 9"):
        slk.CartPole(9)
    # float32 and lists are converted, not refused.
    assert np.array_equal(model.encode([0.0, 0.0, 0.0, 0.0]), model.encode(np.zeros(4, dtype=np.float32)))


def test_bad_formula_and_trace() -> None:
    with pytest.raises(slk.InvalidValue, match="STL") as e:
        slk.stl.parse("always[0,3](x >")
    assert "offset" in str(e.value) or "byte" in str(e.value)
    f = slk.stl.parse("always[0,3](x > 0)")
    with pytest.raises(slk.InvalidValue, match="x"):
        f.robustness({"y": np.zeros(5)})
    with pytest.raises(slk.InvalidValue, match=r"signal `x` must be one-dimensional"):
        f.robustness({"x": np.zeros((5, 2))})


def test_model_files(tmp_path) -> None:
    data = bytearray(MODEL.read_bytes())
    with pytest.raises(slk.FileError, match="nope.slk"):
        slk.Model.load(tmp_path / "nope.slk")
    bad = bytearray(data)
    bad[40] ^= 0xFF
    p = tmp_path / "corrupt.slk"
    p.write_bytes(bytes(bad))
    with pytest.raises(slk.InvalidValue, match="(?i)crc|corrupt"):
        slk.Model.load(p)
    with pytest.raises(slk.InvalidValue, match="(?i)truncated"):
        slk.Model.from_bytes(bytes(data[:30]))
    with pytest.raises(slk.InvalidValue, match="(?i)magic"):
        slk.Model.from_bytes(b"XXXX" + bytes(data[4:]))


def test_bad_configs() -> None:
    with pytest.raises(slk.InvalidValue, match="trajectorys"):
        slk.train({"trajectorys": 10}, out="/tmp/never-written")
    with pytest.raises(slk.InvalidValue, match="control.episodes"):
        slk.train("[control]\nepisodes = 0\n", out="/tmp/never-written")
    with pytest.raises(slk.InvalidValue, match="link parameters"):
        slk.Link(snr_db=15.0, distanse_m=3.0)


def test_a_run_folder_that_exists_says_how_to_resume_in_python(quick_run) -> None:  # type: ignore[no-untyped-def]
    _report, out = quick_run
    with pytest.raises(slk.FileError, match=r"resume=True") as e:
        slk.train(quick=True, out=str(out))
    assert "--resume" not in str(e.value)


def test_a_damaged_unit_file_is_a_python_warning_and_its_unit_is_computed_again(tmp_path) -> None:  # type: ignore[no-untyped-def]
    import slk.experiment as ex

    out = tmp_path / "run"
    todo = ex.prepare(slk.quick_config(), str(out))
    assert len(todo) == 2
    (out / "units" / "d2_snr15_seed0_goal0.json").write_text("{cut in half")
    with pytest.warns(UserWarning, match="d2_snr15_seed0_goal0.json"):
        again = ex.prepare(slk.quick_config(), str(out), resume=True)
    assert again == todo


def test_a_unit_result_that_cannot_be_the_configs_is_refused_naming_the_field(quick_run) -> None:  # type: ignore[no-untyped-def]
    import json

    import slk.experiment as ex

    _report, out = quick_run
    result = json.loads((out / "units" / "d2_snr15_seed0_goal0.json").read_text())
    result["systems"][2]["control"][4]["summary"]["score"] = -5.0
    with pytest.raises(slk.InvalidValue, match=r"systems\[2\]\.control\[4\]\.summary\.score = -5"):
        ex.save_unit(str(out), result)
    result["systems"] = result["systems"][:3]
    with pytest.raises(slk.InvalidValue, match=r"are not the config's"):
        ex.save_unit(str(out), result)


def test_arguments_the_call_would_ignore_are_refused() -> None:
    with pytest.raises(slk.InvalidValue, match="not both"):
        slk.train({"seeds": [0]}, quick=True, out="/tmp/never-written")
    with pytest.raises(slk.InvalidValue, match="snr_db"):
        slk.Link(mean_snr_db=5.0)


def test_an_integer_out_of_range_is_invalid_value_naming_the_argument() -> None:
    model = slk.Model.load(MODEL)
    for call, name in [
        (lambda: slk.Link(seed=-1), "seed"),
        (lambda: slk.simulate(1, 2, seed=2**64), "seed"),
        (lambda: slk.simulate(1, -3), "trajectories"),
        (lambda: slk.Mpc(model, [0.0] * 4, horizon=-1), "horizon"),
        (lambda: slk.Mpc(model, [0.0] * 4, horizon=2**70), "horizon"),
        (lambda: slk.LinkedPlants(-2), "n"),
        (lambda: slk.LinkedPlants(2).reset([1, -1]), r"seeds\[1\]"),
        (lambda: slk.Link().sample_losses(1.5), "n"),
    ]:
        with pytest.raises(slk.InvalidValue, match=name):
            call()


def test_an_error_shows_a_long_value_short() -> None:
    with pytest.raises(slk.InvalidValue) as e:
        slk.train("systems = '" + "a" * 10_000_000 + "'", out="/tmp/never-written")
    msg = str(e.value)
    assert len(msg) < 5000 and "systems" in msg and "more characters" in msg, msg[:300]
    with pytest.raises(slk.InvalidValue) as e:
        slk.train({"systems": [1e-320]}, out="/tmp/never-written")
    assert "1e-320" in str(e.value) and len(str(e.value)) < 1000, str(e.value)


def test_a_finite_value_beyond_the_packets_coding_saturates_and_never_arrives_infinite() -> None:
    import numpy as np

    _ok, got = slk.Link().transmit([1e308, -1e308, 1.5])
    assert np.all(np.isfinite(got)) and got[0] > 3e38 and got[1] < -3e38 and got[2] == 1.5


def test_a_temperature_that_would_overflow_the_soft_min_is_refused() -> None:
    f = slk.stl.parse("always[0,2](p >= 0)")
    with pytest.raises(slk.InvalidValue, match="temperature"):
        f.smooth_robustness({"p": [1.0, 2.0, 3.0]}, 1e-309)
    # The smallest accepted temperature: far from the exact value, but finite.
    assert all(math.isfinite(v) for v in f.smooth_robustness({"p": [1.0, 2.0, 3.0]}, 1e-300))


def test_data_that_cannot_train_is_refused_before_any_folder(tmp_path) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "never"
    with pytest.raises(slk.InvalidValue, match=r"snr_db.*-10 dB"):
        slk.train(slk.quick_config().replace("snr_db = [15.0]", "snr_db = [-10.0]"), out=str(out))
    assert not out.exists()
