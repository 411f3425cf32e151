"""Gymnasium environments: a cart-pole with the wireless link in the loop.

``import slk`` registers ``slk/CartPoleLink-v0`` when Gymnasium is installed
(``gymnasium.make`` and, with ``vectorization_mode="vector_entry_point"``,
``gymnasium.make_vec``; ``gymnasium.make("slk.gym:slk/CartPoleLink-v0")`` imports this module
first)::

    import gymnasium, slk
    env = gymnasium.make("slk/CartPoleLink-v0", system=3, snr_db=5.0)
    obs, info = env.reset(seed=0)

Each step: the sensor sends the state (or, with ``model``, the model's latent) on the uplink;
the observation is what arrived, or the last value that did, followed by 1.0 if this period's
packet arrived (else 0.0); the action (the cart force, N) goes down the downlink and the
actuator holds its last input when the packet is lost; the plant steps. The reward is the
paper's control score spread over the steps (1/101 per step of the score window spent near the
target, upright), so an episode's return is its score in [0, 1]. Episodes are truncated after
the plant's 251 periods; a state that leaves the finite numbers terminates. ``reset(seed=s)``
starts episode 0 of the experiment's closed loop with ``[control] seed = s``: its initial
state, process noise and link draws, so an agent that sends the experiment's inputs sees the
experiment's episode step for step. Requires ``pip install "slk[gym]"``.
"""

from __future__ import annotations

from os import PathLike
from typing import Any, Dict, Mapping, Optional, Sequence, Tuple, Union

import gymnasium
import numpy as np
import numpy.typing as npt
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from slk._slk import LinkedPlants, Model

_Obs = npt.NDArray[Any]  # float64 rows; Any so that gymnasium's Box[...] types fit
_System = Union[int, Mapping[str, Any], str]
_ModelArg = Union[None, Model, str, "PathLike[str]"]

ENV_ID = "slk/CartPoleLink-v0"
"""The id the environments are registered under."""


def _core(n: int, system: _System, snr_db: float, model: _ModelArg, downlink: bool,
          link: Optional[Mapping[str, Any]]) -> LinkedPlants:
    m = Model.load(model) if isinstance(model, (str, PathLike)) else model
    return LinkedPlants(n, system, snr_db, m, downlink, dict(link) if link is not None else None)


_H, _W = 400, 600


def _frame(core: LinkedPlants, arrived: bool) -> npt.NDArray[np.uint8]:
    """A drawing of plant 0 of ``core``: the track around the target (band shaded), the cart,
    the pole, and a square top right, green when this period's uplink packet arrived, red when
    it was lost."""
    x, _u = core.states()
    p, theta = float(x[0][0]), float(x[0][2])
    beta, tol = core.target
    img = np.full((_H, _W, 3), 255, dtype=np.uint8)
    half_span = 3.0  # metres of track either side of the target
    scale = _W / (2 * half_span)
    ground = int(_H * 0.75)

    def px(metres: float) -> int:
        return int(round((metres - beta + half_span) * scale))

    lo, hi = max(px(beta - tol), 0), min(px(beta + tol), _W)
    img[: ground, lo:hi] = (214, 234, 214)  # the target band
    img[ground: ground + 2, :] = (80, 80, 80)  # the track
    c = px(p)
    cw, ch = 50, 30
    x0, x1 = max(c - cw // 2, 0), min(c + cw // 2, _W)
    if x0 < x1:
        img[ground - ch: ground, x0:x1] = (60, 90, 160)  # the cart
    length = 60 + 120 * min(core.pole_length, 1.5) / 1.5
    steps = np.linspace(0.0, 1.0, 200)
    xs = (c + steps * length * np.sin(theta)).astype(int)
    ys = (ground - ch - steps * length * np.cos(theta)).astype(int)
    for dx in (-2, -1, 0, 1, 2):
        ok = (xs + dx >= 0) & (xs + dx < _W) & (ys >= 0) & (ys < _H)
        img[ys[ok], xs[ok] + dx] = (200, 120, 40)  # the pole
    img[10:30, _W - 30: _W - 10] = (40, 170, 60) if arrived else (210, 50, 40)
    return img


def _spaces(core: LinkedPlants) -> Tuple[spaces.Box, spaces.Box]:
    u = core.u_max
    action = spaces.Box(-u, u, shape=(1,), dtype=np.float64)
    obs = spaces.Box(-np.inf, np.inf, shape=(core.obs_dim,), dtype=np.float64)
    return obs, action


class CartPoleLinkEnv(gymnasium.Env[_Obs, _Obs]):
    """One of the paper's cart-poles (or a plant of one's own) behind a lossy wireless link.

    ``system``: a paper id 1–5, or a plant dict / TOML text (a config's ``[[plants]]`` fields);
    ``snr_db``: the link's mean SNR; ``model``: a ``slk.Model`` (or ``.slk`` path) whose latent
    the sensor sends instead of the state; ``downlink``: whether the input crosses the link
    too; ``link``: other link parameters (docs/link.md).
    """

    metadata: Dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, system: _System = 1, snr_db: float = 15.0, model: _ModelArg = None,
                 downlink: bool = True, link: Optional[Mapping[str, Any]] = None,
                 render_mode: Optional[str] = None) -> None:
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self._core = _core(1, system, snr_db, model, downlink, link)
        self.observation_space, self.action_space = _spaces(self._core)
        self.render_mode = render_mode
        self._arrived = True

    def reset(self, *, seed: Optional[int] = None,
              options: Optional[Dict[str, Any]] = None) -> Tuple[_Obs, Dict[str, Any]]:
        super().reset(seed=seed)
        episode = seed if seed is not None else int(self.np_random.integers(0, 2**63))
        obs = self._core.reset([episode])[0]
        self._arrived = bool(obs[-1] == 1.0)
        return obs, self._info()

    def step(self, action: _Obs) -> Tuple[_Obs, float, bool, bool, Dict[str, Any]]:
        u = np.asarray(action, dtype=np.float64).reshape(1)
        obs, reward, terminated, truncated = self._core.step(u)
        self._arrived = bool(obs[0][-1] == 1.0)
        return obs[0], float(reward[0]), bool(terminated[0]), bool(truncated[0]), self._info()

    def render(self) -> Optional[npt.NDArray[np.uint8]]:
        """The current frame as an ``(400, 600, 3)`` uint8 array with ``render_mode="rgb_array"``,
        else None."""
        if self.render_mode != "rgb_array":
            return None
        return _frame(self._core, self._arrived)

    def _info(self) -> Dict[str, Any]:
        x, u = self._core.states()
        return {"state": x[0], "applied": float(u[0])}


class CartPoleLinkVecEnv(VectorEnv[_Obs, _Obs, _Obs]):
    """``num_envs`` independent :class:`CartPoleLinkEnv` plants stepped in one Rust call.

    ``reset(seed=s)`` seeds plant i with ``s + i``; a finished plant is reset on the next
    step (``AutoresetMode.NEXT_STEP``: that step ignores its action and returns its first
    observation with reward 0) with a seed drawn from the vector's generator.
    """

    metadata: Dict[str, Any] = {"autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, system: _System = 1, snr_db: float = 15.0,
                 model: _ModelArg = None, downlink: bool = True,
                 link: Optional[Mapping[str, Any]] = None,
                 render_mode: Optional[str] = None) -> None:
        if render_mode is not None:
            raise ValueError(f"render_mode must be None (no rendering), got {render_mode!r}")
        self.num_envs = num_envs
        self._core = _core(num_envs, system, snr_db, model, downlink, link)
        self.single_observation_space, self.single_action_space = _spaces(self._core)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.render_mode = render_mode
        self._ended = np.zeros(num_envs, dtype=bool)

    def _draw(self, n: int) -> list[int]:
        return [int(s) for s in self.np_random.integers(0, 2**63, size=n)]

    def reset(self, *, seed: Union[None, int, Sequence[int]] = None,
              options: Optional[Dict[str, Any]] = None) -> Tuple[_Obs, Dict[str, Any]]:
        n = self.num_envs
        if seed is None:
            super().reset(seed=None)
            seeds = self._draw(n)
        elif isinstance(seed, int):
            super().reset(seed=seed)
            seeds = [seed + i for i in range(n)]
        else:
            seeds = [int(s) for s in seed]
            if len(seeds) != n:
                raise ValueError(f"seed must be an int or {n} ints, got {len(seeds)}")
            super().reset(seed=seeds[0])
        obs = self._core.reset(seeds)
        self._ended[:] = False
        return obs, {}

    def step(self, actions: _Obs) -> Tuple[_Obs, _Obs, _Obs, _Obs, Dict[str, Any]]:
        u = np.asarray(actions, dtype=np.float64).reshape(self.num_envs)
        restart = np.flatnonzero(self._ended).tolist()
        if restart:
            self._core.reset(self._draw(len(restart)), restart)
        obs, reward, terminated, truncated = self._core.step(u, restart)
        self._ended = terminated | truncated
        return obs, reward, terminated, truncated, {}


def _register() -> None:
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(
            id=ENV_ID,
            entry_point="slk.gym:CartPoleLinkEnv",
            vector_entry_point="slk.gym:CartPoleLinkVecEnv",
        )


_register()

__all__ = ["ENV_ID", "CartPoleLinkEnv", "CartPoleLinkVecEnv"]
