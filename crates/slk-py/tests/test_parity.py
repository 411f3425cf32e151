"""Python results equal the Rust crates' bit for bit."""

import numpy as np

import slk


def test_simulated_trajectories_equal_rust(rust_reference: dict) -> None:
    ref = rust_reference["trajectory"]
    got = slk.simulate(ref["system"], ref["trajectories"], seed=ref["seed"])
    states = np.array(ref["states"], dtype=np.float64)
    inputs = np.array(ref["inputs"], dtype=np.float64)
    assert got["states"].shape == states.shape == (3, 252, 4)
    assert got["states"].dtype == np.float64
    assert np.array_equal(got["states"], states)
    assert np.array_equal(got["inputs"], inputs)
    # Another seed gives other trajectories.
    other = slk.simulate(ref["system"], ref["trajectories"], seed=ref["seed"] + 1)
    assert not np.array_equal(other["states"], states)


def test_robustness_signals_equal_rust(rust_reference: dict) -> None:
    ref = rust_reference["robustness"]
    t0 = np.array(rust_reference["trajectory"]["states"][0])
    trace = {"p": t0[:, 0], "theta": t0[:, 2]}
    f = slk.stl.parse(ref["formula"])
    assert np.array_equal(f.robustness(trace), np.array(ref["values"]))
    smooth = f.smooth_robustness(trace, ref["smooth_temperature"])
    assert np.array_equal(smooth, np.array(ref["smooth"]))


def test_model_predictions_equal_rust(rust_reference: dict) -> None:
    ref = rust_reference["model"]
    model = slk.Model.load(ref["path"])
    traj = rust_reference["trajectory"]
    x = np.array(traj["states"][0][:-1])
    u = np.array(traj["inputs"][0]).reshape(-1, 1)
    z = model.encode(x)
    assert np.array_equal(z, np.array(ref["z"]))
    z1 = model.predict(z, u)
    assert np.array_equal(z1, np.array(ref["z_next"]))
    assert np.array_equal(model.decode(z1), np.array(ref["x_next"]))
    # One state at a time gives the same bits as the batch.
    assert np.array_equal(model.encode(x[5]), z[5])
    assert np.array_equal(model.predict_state(x[5], u[5]), np.array(ref["x_next"][5]))
