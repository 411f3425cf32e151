"""Type stubs of the Rust extension module ``slk._slk``."""

from os import PathLike
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple, Union, final

import numpy as np
import numpy.typing as npt

_Array = npt.NDArray[np.float64]
_ArrayLike = Union[npt.ArrayLike, Sequence[float]]
_Trace = Mapping[str, _ArrayLike]
_Params = Optional[Mapping[str, float]]
_Path = Union[str, PathLike[str]]

__version__: str
__all__ = [
    "CartPole",
    "simulate",
    "Link",
    "Formula",
    "Monitor",
    "parse",
    "Model",
    "Mpc",
    "DecodedMpc",
    "fit_state_model",
    "lqr_gain",
    "train",
    "default_config",
    "quick_config",
    "experiment_units",
    "experiment_run_unit",
    "experiment_prepare",
    "experiment_save_unit",
    "experiment_assemble",
    "fleet",
    "fleet_quick_config",
    "fleet_jobs",
    "fleet_seeds",
    "fleet_adapt",
    "fleet_run_job",
    "fleet_assemble",
    "LinkedPlants",
    "__version__",
    "SlkError",
    "InvalidValue",
    "FileError",
]

class SlkError(Exception):
    """Base class of every error slk raises."""

class InvalidValue(SlkError, ValueError):
    """A bad value: wrong shape or dtype, a NaN, a bad formula, a damaged model file, a bad config."""

class FileError(SlkError, OSError):
    """A file could not be read or written."""

@final
class CartPole:
    """One of the paper's cart-pole systems (1–5), or a plant of one's own."""

    def __new__(cls, system: Union[int, Mapping[str, Any], str, None] = None) -> CartPole: ...
    @property
    def system(self) -> int: ...
    @property
    def beta(self) -> float: ...
    @property
    def u_max(self) -> float: ...
    @property
    def tau(self) -> float: ...
    def setpoint(self) -> _Array: ...
    def step(self, x: _ArrayLike, u: float) -> _Array: ...
    def lqr_gain(self) -> _Array: ...
    def linearize(self) -> Tuple[_Array, _Array]: ...

def simulate(
    system: Union[int, Mapping[str, Any], str], trajectories: int, seed: int = 0, explore: bool = True
) -> Dict[str, _Array]: ...

@final
class Link:
    """A TDD wireless link with Rayleigh fading and a ledger."""

    def __new__(cls, snr_db: float = 15.0, seed: int = 0, **params: Any) -> Link: ...
    def outage_probability(self) -> float: ...
    def params(self) -> Dict[str, Any]: ...
    def transmit(self, values: _ArrayLike, direction: str = "uplink") -> Tuple[bool, _Array]: ...
    def sample_losses(self, n: int, direction: str = "uplink") -> npt.NDArray[np.bool_]: ...
    def ledger(self) -> Dict[str, Any]: ...

@final
class Formula:
    """A parsed STL formula."""

    def robustness(self, trace: _Trace, params: _Params = None) -> _Array: ...
    def smooth_robustness(self, trace: _Trace, temperature: float, params: _Params = None) -> _Array: ...
    def smooth_gradient(
        self, trace: _Trace, temperature: float, at: int = 0, params: _Params = None
    ) -> Tuple[float, Dict[str, _Array]]: ...
    def gradient(self, trace: _Trace, at: int = 0, params: _Params = None) -> Tuple[float, Dict[str, _Array]]: ...

def parse(text: str) -> Formula: ...

@final
class Monitor:
    """Online STL monitor."""

    def __new__(cls, formula: Formula, signals: Sequence[str], params: _Params = None) -> Monitor: ...
    def push(self, sample: _ArrayLike) -> int: ...
    def values(self) -> _Array: ...
    def pending(self) -> Optional[Tuple[int, float, float]]: ...
    def finish(self) -> _Array: ...

@final
class Model:
    """A trained latent Koopman model (.slk)."""

    @staticmethod
    def load(path: _Path) -> Model: ...
    @staticmethod
    def from_bytes(data: bytes) -> Model: ...
    def to_bytes(self) -> bytes: ...
    def save(self, path: _Path) -> None: ...
    def to_safetensors(self, path: _Path) -> None: ...
    @staticmethod
    def from_safetensors(path: _Path) -> Model: ...
    @property
    def p(self) -> int: ...
    @property
    def q(self) -> int: ...
    @property
    def d(self) -> int: ...
    @property
    def has_lsk(self) -> bool: ...
    def koopman(self) -> Tuple[_Array, _Array]: ...
    def plant(self) -> Optional[Tuple[_Array, _Array, _Array]]: ...
    def weights(self) -> Dict[str, _Array]: ...
    def encode(self, x: _ArrayLike) -> _Array: ...
    def decode(self, z: _ArrayLike) -> _Array: ...
    def predict(self, z: _ArrayLike, u: _ArrayLike) -> _Array: ...
    def predict_state(self, x: _ArrayLike, u: _ArrayLike) -> _Array: ...

@final
class Mpc:
    """The experiment's latent MPC on Clarabel.

    ``target`` is the state (4,) to hold (cart position m, velocity m/s, angle rad, angular
    velocity rad/s); unset ``q_x``, ``horizon`` and ``r`` take the experiment's defaults
    (``slk.default_config()``'s ``[control]``); ``u_max`` bounds |u| (N; ``None``, the default: unbounded);
    ``terminal`` is ``"riccati"`` (default; ``"stage"`` where the model's pair cannot be
    stabilised) or ``"stage"``. ``step`` returns the plan's first input (q,) and a status:
    ``"solved"``, ``"almost-solved"``, ``"max-iterations"``, ``"infeasible"`` or
    ``"numerical-error"`` (the last three apply the previous input).
    """

    def __new__(
        cls,
        model: Model,
        target: _ArrayLike,
        q_x: Optional[_ArrayLike] = None,
        horizon: Optional[int] = None,
        r: Optional[float] = None,
        u_max: Optional[float] = None,
        terminal: str = "riccati",
    ) -> Mpc: ...
    def step(self, z: _ArrayLike, u_prev: _ArrayLike) -> Tuple[_Array, str]: ...
    @property
    def failures(self) -> int: ...
    @property
    def terminal(self) -> str: ...

@final
class DecodedMpc:
    """The experiment's decoded-state MPC: state-space MPC on ``x' = A x + B u`` from the decoded latent.

    ``a`` (4, 4) and ``b`` (4,) come from :func:`fit_state_model` on data that crossed the
    link; the other arguments and the statuses are :class:`Mpc`'s. ``step(z, u_prev)`` decodes
    the latent ``z`` (d,) and returns the first input (q,) and the status.
    """

    def __new__(
        cls,
        model: Model,
        a: _ArrayLike,
        b: _ArrayLike,
        target: _ArrayLike,
        q_x: Optional[_ArrayLike] = None,
        horizon: Optional[int] = None,
        r: Optional[float] = None,
        u_max: Optional[float] = None,
        terminal: str = "riccati",
    ) -> DecodedMpc: ...
    def step(self, z: _ArrayLike, u_prev: _ArrayLike) -> Tuple[_Array, str]: ...
    @property
    def failures(self) -> int: ...

def lqr_gain(a: _ArrayLike, b: _ArrayLike, target: _ArrayLike) -> _Array:
    """The experiment's decoded-lqr gain K (4,) of ``x' = A x + B u`` with the data controller's weights: ``u = -K (x - target)``."""
    ...

def fit_state_model(states: _ArrayLike, inputs: _ArrayLike) -> Tuple[_Array, _Array]:
    """Least-squares ``x' = A x + B u`` over one trajectory: states (n+1, 4), inputs (n,) -> (A (4, 4), B (4,))."""
    ...

def train(
    config: Union[None, Mapping[str, Any], str] = None,
    out: Optional[_Path] = None,
    quick: bool = False,
    resume: bool = False,
) -> Dict[str, Any]: ...
def default_config() -> str: ...
def quick_config() -> str: ...

_Config = Union[None, Mapping[str, Any], str]
_Unit = Dict[str, Any]

def experiment_units(config: _Config = None) -> list[_Unit]: ...
def experiment_run_unit(config: Union[Mapping[str, Any], str], unit: Mapping[str, Any], models: Optional[_Path] = None) -> str: ...
def experiment_prepare(config: Union[Mapping[str, Any], str], out: _Path, resume: bool = False) -> list[_Unit]: ...
def experiment_save_unit(out: _Path, result: Union[str, Mapping[str, Any]]) -> None: ...
def experiment_assemble(
    config: Union[Mapping[str, Any], str], results: list[Union[str, Mapping[str, Any]]], out: _Path
) -> Dict[str, Any]: ...
def fleet(
    config: Union[None, Mapping[str, Any], str] = None,
    out: Optional[_Path] = None,
    quick: bool = False,
    threads: int = 0,
) -> List[Dict[str, Any]]: ...
def fleet_quick_config() -> str: ...
def fleet_seeds(config: Union[Mapping[str, Any], str]) -> str: ...
def fleet_jobs(config: Union[None, Mapping[str, Any], str] = None) -> List[Dict[str, Any]]: ...
def fleet_adapt(config: Union[Mapping[str, Any], str], seed: int, threads: int = 0) -> str: ...
def fleet_run_job(
    config: Union[Mapping[str, Any], str], adapted: Union[str, Mapping[str, Any]], job: Mapping[str, Any]
) -> str: ...
def fleet_assemble(
    config: Union[Mapping[str, Any], str],
    adapted: Sequence[Union[str, Mapping[str, Any]]],
    runs: Sequence[Union[str, Mapping[str, Any]]],
    out: _Path,
) -> List[Dict[str, Any]]: ...
@final
class LinkedPlants:
    """Many cart-poles, each with its own wireless link in the loop, stepped in one call."""

    def __new__(
        cls,
        n: int = 1,
        system: Union[None, int, Mapping[str, Any], str] = None,
        snr_db: float = 15.0,
        model: Optional[Model] = None,
        downlink: bool = True,
        link: Optional[Mapping[str, Any]] = None,
    ) -> LinkedPlants: ...
    @property
    def n(self) -> int: ...
    @property
    def obs_dim(self) -> int: ...
    @property
    def u_max(self) -> float: ...
    @property
    def steps(self) -> int: ...
    @property
    def target(self) -> Tuple[float, float]: ...
    @property
    def pole_length(self) -> float: ...
    def reset(self, seeds: Sequence[int], indices: Optional[Sequence[int]] = None) -> _Array: ...
    def step(
        self, actions: _ArrayLike, skip: Optional[Sequence[int]] = None
    ) -> Tuple[_Array, _Array, npt.NDArray[np.bool_], npt.NDArray[np.bool_]]: ...
    def states(self) -> Tuple[_Array, _Array]: ...
