"""The API behaves as its documentation says, beside independent computations."""

import math
import pydoc

import numpy as np

import slk
from conftest import MODEL


def test_help_shows_documentation() -> None:
    text = pydoc.render_doc(slk.Model, renderer=pydoc.plaintext)
    assert "latent Koopman model" in text and "encode" in text and "predict" in text
    assert "Rust core" in (slk.__doc__ or "")


def test_cartpole_and_simulate() -> None:
    cp = slk.CartPole(1)
    x = cp.step(np.array([0.0, 0.0, 0.05, 0.0]), 0.0)
    assert x.shape == (4,) and x[2] > 0.05  # the pole falls further from upright
    a, b = cp.linearize()
    assert a.shape == (4, 4) and b.shape == (4,)
    # The linearisation predicts a small step from near upright closely.
    x0 = np.array([cp.beta, 0.0, 1e-4, 0.0])
    lin = x0 + a @ (x0 - cp.setpoint()) - (x0 - cp.setpoint())
    assert np.allclose(cp.step(x0, 0.0), lin, atol=1e-7)
    sim = slk.simulate(3, 2, seed=1)
    assert sim["states"].shape == (2, 252, 4) and sim["inputs"].shape == (2, 251)
    assert np.all(np.abs(sim["inputs"]) <= slk.CartPole(3).u_max)


def test_link_outage_matches_the_closed_form() -> None:
    link = slk.Link(snr_db=5.0, seed=3)
    p = link.outage_probability()
    # Rayleigh: P(out) = 1 − exp(−(2^{R/B} − 1)/γ̄) with R = B.
    assert math.isclose(p, 1 - math.exp(-1 / 10 ** 0.5), rel_tol=1e-12)
    lost = 1 - link.sample_losses(200_000).mean()
    assert abs(lost - p) < 4 * math.sqrt(p * (1 - p) / 200_000)
    ok, got = link.transmit(np.array([1.0, 2.0]))
    assert got.tolist() == [1.0, 2.0]
    assert link.ledger()["uplink"]["packets_attempted"] == 1


def test_stl_against_numpy() -> None:
    rng = np.random.default_rng(0)
    x = rng.normal(size=500)
    f = slk.stl.parse("always[0,10](x > -1)")
    r = f.robustness({"x": x})
    naive = np.array([np.min(x[k : k + 11]) + 1 for k in range(len(x))])
    assert np.array_equal(r, naive)
    rho, g = f.smooth_gradient({"x": x}, 50.0, at=3)
    h = 1e-6
    k = int(np.argmin(x[3:14])) + 3
    xp = x.copy()
    xp[k] += h
    fd = (f.smooth_robustness({"x": xp}, 50.0)[3] - rho) / h
    assert abs(fd - g["x"][k]) < 1e-4
    m = slk.stl.Monitor(f, ["x"])
    for v in x:
        m.push([v])
    assert np.array_equal(m.finish(), r)


def test_model_and_mpc() -> None:
    model = slk.Model.load(MODEL)
    assert (model.p, model.q) == (4, 1)
    ka, kb = model.koopman()
    z = model.encode(np.zeros(4))
    assert np.allclose(model.predict(z, [0.5]), ka @ z + kb @ [0.5], atol=1e-6)
    again = slk.Model.from_bytes(model.to_bytes())
    assert np.array_equal(again.encode(np.ones(4)), model.encode(np.ones(4)))
    mpc = slk.Mpc(model, [0.0, 0.0, 0.0, 0.0], u_max=2.0)
    u, status = mpc.step(model.encode(np.array([0.3, 0.0, 0.1, 0.0])), [0.0])
    assert status in ("solved", "almost-solved") and abs(u[0]) <= 2.0 + 1e-9


def test_model_equals_the_same_network_written_in_numpy() -> None:
    model = slk.Model.load(MODEL)
    w = model.weights()
    ka, kb = model.koopman()
    assert w["encoder.w1"].shape == (4, model.weights()["encoder.b1"].shape[0])
    x = np.random.default_rng(1).normal(scale=0.5, size=(1000, 4))
    u = np.random.default_rng(2).normal(size=(1000, 1))
    h = np.maximum((x - w["x_mean"]) / w["x_std"] @ w["encoder.w1"] + w["encoder.b1"], 0.0)
    z = 1.0 / (1.0 + np.exp(-(h @ w["encoder.w2"] + w["encoder.b2"])))
    z1 = z @ ka.T + u @ kb.T
    h = np.maximum(z1 @ w["decoder.w1"] + w["decoder.b1"], 0.0)
    x1 = (h @ w["decoder.w2"] + w["decoder.b2"]) * w["x_std"] + w["x_mean"]
    # slk computes in float32 (as on the device); numpy here in float64.
    assert np.allclose(model.encode(x), z, atol=1e-5)
    assert np.allclose(model.predict_state(x, u), x1, atol=1e-4)


def test_mpc_help_says_what_the_arguments_are() -> None:
    # help(slk.Mpc) shows the signature with real defaults and what target, u_max and the
    # statuses are.
    import inspect

    for cls in (slk.Mpc, slk.DecodedMpc):
        sig = inspect.signature(cls)
        assert sig.parameters["u_max"].default is None, sig
        assert sig.parameters["terminal"].default == "riccati", sig
        doc = cls.__doc__ or ""
        assert "target" in doc and "rad" in doc and "solved" in doc, doc


def test_mpc_takes_the_experiments_defaults_and_its_validator() -> None:
    model = slk.Model.load(MODEL)
    mpc = slk.Mpc(model, [0.0, 0.0, 0.0, 0.0], u_max=30.0)
    assert mpc.terminal in ("riccati", "stage")
    assert slk.Mpc(model, np.zeros(4), terminal="stage").terminal == "stage"
    for bad in (
        dict(horizon=10**7),
        dict(horizon=0),
        dict(q_x=[-1.0, 1.0, 1.0, 1.0]),
        dict(r=0.0),
        dict(terminal="neither"),
        dict(u_max=float("nan")),
        dict(u_max=-1.0),
    ):
        try:
            slk.Mpc(model, np.zeros(4), **bad)  # type: ignore[arg-type]
        except slk.InvalidValue:
            continue
        raise AssertionError(f"accepted {bad}")


def test_decoded_mpc_plans_on_a_state_model_fitted_from_data() -> None:
    model = slk.Model.load(MODEL)
    sim = slk.simulate(1, 1, seed=3)
    a, b = slk.fit_state_model(sim["states"][0], sim["inputs"][0])
    assert a.shape == (4, 4) and b.shape == (4,)
    # The fitted model predicts the data's next states closely.
    x, u = sim["states"][0], sim["inputs"][0]
    pred = x[:-1] @ a.T + np.outer(u, b)
    assert np.abs(pred - x[1:]).max() < 0.05
    # The decoded LQR's gain of the fitted model: the loop x' = (A - B K) x is stable.
    k = slk.lqr_gain(a, b, np.zeros(4))
    assert k.shape == (4,) and max(abs(np.linalg.eigvals(a - np.outer(b, k)))) < 1.0
    mpc = slk.DecodedMpc(model, a, b, [0.0, 0.0, 0.0, 0.0], u_max=30.0)
    u0, status = mpc.step(model.encode(np.array([0.3, 0.0, 0.05, 0.0])), [0.0])
    assert status in ("solved", "almost-solved") and abs(u0[0]) <= 30.0 + 1e-9
    try:
        slk.fit_state_model(x, u[:-1])
    except slk.InvalidValue as e:
        assert "inputs" in str(e)
    else:
        raise AssertionError("accepted mismatched inputs")
