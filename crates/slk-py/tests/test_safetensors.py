"""Weights out and in: a ``.slk`` as safetensors, read by the PyPI ``safetensors`` package and
run by an independent numpy forward pass; safetensors back to ``.slk`` bit for bit."""

import numpy as np
from safetensors.numpy import load_file

import slk
from conftest import MODEL


def forward(t: dict, x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Ψ⁻¹(K_A Ψ(x) + K_B u) in float64 from the tensors alone (docs/format.md's layout)."""
    f = {k: v.astype(np.float64) for k, v in t.items()}
    xn = (x - f["norm.x_mean"]) / f["norm.x_std"]
    h = np.maximum(xn @ f["encoder.w1"] + f["encoder.b1"], 0.0)
    z = 1.0 / (1.0 + np.exp(-(h @ f["encoder.w2"] + f["encoder.b2"])))
    k_a, k_b = f["koopman.d_a"], f["koopman.d_b"]
    if "lsk.l_a" in f:
        k_a, k_b = f["lsk.l_a"] @ k_a, f["lsk.l_b"] @ k_b
    z1 = z @ k_a.T + (u / f["norm.u_scale"]) @ k_b.T
    h = np.maximum(z1 @ f["decoder.w1"] + f["decoder.b1"], 0.0)
    return (h @ f["decoder.w2"] + f["decoder.b2"]) * f["norm.x_std"] + f["norm.x_mean"]


def test_export_read_by_safetensors_predicts_like_the_model_and_round_trips(tmp_path) -> None:  # type: ignore[no-untyped-def]
    model = slk.Model.load(MODEL)
    path = tmp_path / "m.safetensors"
    model.to_safetensors(path)
    tensors = load_file(str(path))
    assert tensors["encoder.w1"].shape[0] == 4 and tensors["encoder.w2"].shape[1] == model.d
    assert tensors["encoder.w1"].dtype == np.float32
    rng = np.random.default_rng(0)
    x = rng.uniform(-1, 1, size=(200, 4))
    u = rng.uniform(-5, 5, size=(200, 1))
    ours = forward(tensors, x, u)
    theirs = model.predict_state(x, u)
    assert np.max(np.abs(ours - theirs)) <= 1e-6 * max(1.0, float(np.max(np.abs(theirs))))
    back = slk.Model.from_safetensors(path)
    assert back.to_bytes() == model.to_bytes()


def test_damaged_safetensors_are_invalid_values(tmp_path) -> None:  # type: ignore[no-untyped-def]
    import pytest

    p = tmp_path / "bad.safetensors"
    p.write_bytes(b"\x08\x00\x00\x00\x00\x00\x00\x00{}")
    with pytest.raises(slk.InvalidValue, match="safetensors"):
        slk.Model.from_safetensors(p)
    with pytest.raises(slk.FileError):
        slk.Model.from_safetensors(tmp_path / "missing.safetensors")
