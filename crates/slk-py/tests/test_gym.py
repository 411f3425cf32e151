"""The Gymnasium environments: the checker passes, an episode is the experiment's closed loop
step for step on the same seed, the vector steps like single environments."""

import os
import warnings

import numpy as np
import pytest

import slk
from conftest import MODEL

# CI installs gymnasium (the `test` extra) and sets SLK_REQUIRE_OPTIONAL=1: no skip there.
if os.environ.get("SLK_REQUIRE_OPTIONAL") == "1":
    import gymnasium
else:
    gymnasium = pytest.importorskip("gymnasium")

import slk.gym  # noqa: E402
from gymnasium.utils.env_checker import check_env  # noqa: E402


def policy(obs: np.ndarray, cp: slk.CartPole) -> float:
    """The plant's LQR on whatever state arrived (a deterministic function of the observation)."""
    return float(-cp.lqr_gain() @ (obs[:4] - cp.setpoint()))


def test_check_env_passes_for_state_and_latent_payloads() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the checker's advice on unbounded / unnormalised boxes
        check_env(slk.gym.CartPoleLinkEnv(system=2, snr_db=5.0), skip_render_check=True)
        env = gymnasium.make(slk.gym.ENV_ID, system=1, model=str(MODEL))
        check_env(env.unwrapped, skip_render_check=True)
    assert env.observation_space.shape == (slk.Model.load(MODEL).d + 1,)


@pytest.mark.parametrize("which", [0, 1])
def test_an_episode_equals_the_experiments_closed_loop_step_for_step(rust_reference: dict, which: int) -> None:
    """Episode 0 of the experiment's closed loop (one input a packet, no tracking), recorded by
    the Rust crates: sending its inputs, the environment gives its states, applied inputs,
    uplink deliveries and score, bit for bit, on the same seed."""
    ref = rust_reference["episodes"][which]
    env = slk.gym.CartPoleLinkEnv(system=ref["system"], snr_db=ref["snr_db"],
                                  model=str(MODEL) if ref["latent"] else None)
    obs, info = env.reset(seed=ref["seed"])
    states = np.array(ref["states"])
    assert np.array_equal(info["state"], states[0]) and obs[-1] == float(ref["uplink"][0])
    total = 0.0  # the first step's reward carries the initial state's share
    steps = len(ref["sent"])
    assert steps == cp_steps(env)
    for k, u in enumerate(ref["sent"]):
        obs, reward, terminated, truncated, info = env.step(np.array([u]))
        total += reward
        assert np.array_equal(info["state"], states[k + 1]), k
        assert info["applied"] == ref["applied"][k], k
        if k + 1 < steps:
            assert obs[-1] == float(ref["uplink"][k + 1]), k
        assert not terminated and truncated == (k + 1 == steps)
    assert abs(total - ref["score"]) < 1e-12
    assert not all(ref["downlink"]) and not all(ref["uplink"])  # the 5 dB link really drops packets
    with pytest.raises(slk.InvalidValue, match="reset it first"):
        env.step(np.array([0.0]))


def cp_steps(env: "slk.gym.CartPoleLinkEnv") -> int:
    return env._core.steps


def test_the_vector_steps_like_single_environments_and_resets_finished_plants() -> None:
    n = 3
    vec = gymnasium.make_vec(slk.gym.ENV_ID, num_envs=n, vectorization_mode="vector_entry_point",
                             system=2, snr_db=10.0)
    assert isinstance(vec, slk.gym.CartPoleLinkVecEnv)
    singles = [slk.gym.CartPoleLinkEnv(system=2, snr_db=10.0) for _ in range(n)]
    obs, _ = vec.reset(seed=5)
    expect = np.stack([e.reset(seed=5 + i)[0] for i, e in enumerate(singles)])
    assert np.array_equal(obs, expect)
    cp = slk.CartPole(2)
    for k in range(251):
        u = np.array([[policy(o, cp)] for o in obs]) * (1.0 + 0.1 * np.arange(n))[:, None]
        obs, reward, term, trunc, _ = vec.step(u)
        for i, e in enumerate(singles):
            o, r, te, tr, _ = e.step(u[i])
            assert np.array_equal(obs[i], o) and reward[i] == r and (term[i], trunc[i]) == (te, tr), (k, i)
    assert trunc.all()
    # NEXT_STEP autoreset: the next step starts new episodes (reward 0, fresh observations).
    obs, reward, term, trunc, _ = vec.step(np.zeros((n, 1)))
    assert not reward.any() and not term.any() and not trunc.any()
    states, applied = vec._core.states()
    assert not applied.any()
    obs, reward, *_ = vec.step(np.zeros((n, 1)))  # and the episodes go on
    assert not np.array_equal(vec._core.states()[0], states)


def test_bad_arguments_raise_named_errors() -> None:
    with pytest.raises(slk.InvalidValue, match="`n`"):
        slk.LinkedPlants(0)
    with pytest.raises(slk.InvalidValue, match="snr_db"):
        slk.LinkedPlants(1, snr_db=float("nan"))
    with pytest.raises(slk.InvalidValue, match="tx_power_w"):
        slk.LinkedPlants(1, link={"tx_power_w": float("inf")})
    plants = slk.LinkedPlants(2)
    with pytest.raises(slk.InvalidValue, match="not been reset"):
        plants.step([0.0, 0.0])
    plants.reset([1, 2])
    with pytest.raises(slk.InvalidValue, match=r"`actions`.*index 1"):
        plants.step([0.0, float("nan")])
    with pytest.raises(slk.InvalidValue, match="one input per plant"):
        plants.step([0.0])
    with pytest.raises(slk.InvalidValue, match="one seed per plant"):
        plants.reset([1])
    with pytest.raises(slk.InvalidValue, match=r"indices\[0\]"):
        plants.reset([1], [5])
    with pytest.raises(slk.InvalidValue, match=r"skip\[0\]"):
        plants.step([0.0, 0.0], [9])


def test_import_slk_alone_registers_the_environment() -> None:
    import subprocess
    import sys

    code = "import gymnasium, slk; e = gymnasium.make('slk/CartPoleLink-v0'); e.reset(seed=0); print('ok')"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr


def test_rgb_array_frames_draw_the_cart_pole_and_the_link() -> None:
    env = gymnasium.make("slk/CartPoleLink-v0", system=2, snr_db=5.0, render_mode="rgb_array")
    env.reset(seed=3)
    first = env.render()
    assert first.shape == (400, 600, 3) and first.dtype == np.uint8
    frames = [first]
    arrived = []
    for _ in range(30):
        obs, *_ = env.step(np.array([5.0]))
        frames.append(env.render())
        arrived.append(obs[-1] == 1.0)
    # The cart moves under a constant push, so frames differ.
    assert any((f != first).any() for f in frames[1:])
    # The link square: green after a delivered packet, red after a lost one (5 dB loses some).
    for f, ok in zip(frames[1:], arrived):
        r, g, _b = (int(v) for v in f[20, 580])
        assert (g > r) == ok
    assert not all(arrived) and any(arrived)
    with pytest.raises(ValueError, match="rgb_array"):
        slk.gym.CartPoleLinkEnv(render_mode="human")
    assert slk.gym.CartPoleLinkEnv().render() is None
