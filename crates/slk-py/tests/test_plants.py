"""A plant of one's own from Python: the same tables as a config's ``[[plants]]``."""

import numpy as np
import pytest

import slk

PLANT = {
    "name": "light-cart-long-pole",
    "pole_mass": 2.0,
    "cart_mass": 8.0,
    "pole_length": 0.9,
    "cart_friction": 0.5,
    "beta": 1.5,
}


def test_simulate_and_cartpole_take_a_plant_as_a_dict_or_toml_text() -> None:
    a = slk.simulate(PLANT, trajectories=3, seed=1)
    text = "\n".join(f"{k} = {v!r}" if isinstance(v, str) else f"{k} = {v}" for k, v in PLANT.items())
    text = text.replace("'", '"')
    b = slk.simulate(text, trajectories=3, seed=1)
    assert a["states"].shape == (3, 252, 4)
    np.testing.assert_array_equal(a["states"], b["states"])
    # The rule follower holds its own target.
    assert np.all(np.abs(a["states"][:, 151:, 0] - 1.5) < 0.2)
    p = slk.CartPole(PLANT)
    assert p.system == 101 and p.beta == 1.5
    assert not np.allclose(p.lqr_gain(), slk.CartPole(1).lqr_gain())


@pytest.mark.parametrize(
    ("field", "value"),
    [("pole_mass", -1.0), ("cart_mass", 0.0), ("pole_length", 0.0), ("pole_mass", float("nan")), ("beta", 1e6)],
)
def test_bad_plants_name_the_field(field: str, value: float) -> None:
    with pytest.raises(slk.InvalidValue, match=field):
        slk.simulate({**PLANT, field: value}, trajectories=2)


def test_unknown_plant_fields_are_refused() -> None:
    with pytest.raises(slk.InvalidValue, match="colour"):
        slk.CartPole({**PLANT, "colour": "red"})


def test_train_runs_a_plant_and_its_models_load(tmp_path) -> None:  # type: ignore[no-untyped-def]
    config = {
        "systems": [1],
        "plants": [PLANT],
        "latent_dims": [2],
        "snr_db": [15.0],
        "seeds": [0],
        "goal_weights": [10.0],
        "trajectories": 30,
        "adapt_fraction": 0.3,
        "dsk": {"max_epochs": 10},
        "lsk": {"max_epochs": 10},
        "control": {"episodes": 2},
    }
    out = tmp_path / "run"
    report = slk.train(config, out=str(out))
    assert report["config"]["plants"][0]["name"] == PLANT["name"]
    model = slk.Model.load(str(out / "models" / "d2_snr15_seed0_goal10" / "proposed_system101.slk"))
    z = model.encode(np.zeros((3, 4)))
    assert z.shape == (3, 2) and np.all(np.isfinite(z))
    with pytest.raises(slk.InvalidValue, match="plants"):
        slk.train({**config, "plants": [{**PLANT, "pole_length": 0.0}]}, out=str(tmp_path / "bad"))
    assert not (tmp_path / "bad").exists()
