"""slk: semantic logical Koopman control over lossy links, with a Rust core.

The paper's cart-pole plants (:class:`CartPole`, :func:`simulate`), the wireless link
(:class:`Link`), signal temporal logic (:mod:`slk.stl`), trained latent models
(:class:`Model`), the experiment's controllers (latent MPC :class:`Mpc`; :class:`DecodedMpc` on a
full-state model from :func:`fit_state_model`, whose LQR gain :func:`lqr_gain` is the decoded LQR's), the whole experiment (:func:`train`) and its
units one by one (:mod:`slk.experiment`; Ray sweeps in :mod:`slk.sweep`), and many plants
with their links in one call (:class:`LinkedPlants`; Gymnasium environments in :mod:`slk.gym`).
Arrays are float64 numpy arrays in and out. Every error is an :class:`SlkError`; bad
values raise :class:`InvalidValue` (a ``ValueError``), files :class:`FileError` (an
``OSError``).
"""

from slk import experiment, stl
from slk._slk import (
    CartPole,
    DecodedMpc,
    Link,
    LinkedPlants,
    Model,
    Mpc,
    __version__,
    default_config,
    fit_state_model,
    lqr_gain,
    quick_config,
    simulate,
    train,
)
from slk.errors import FileError, InvalidValue, SlkError


def _register_gym() -> None:
    """Registers ``slk/CartPoleLink-v0`` with Gymnasium when it is installed (Gymnasium 1.x
    loads no plugins), without importing :mod:`slk.gym` until an environment is made."""
    try:
        import gymnasium
    except ImportError:
        return
    if "slk/CartPoleLink-v0" not in gymnasium.registry:
        gymnasium.register(
            id="slk/CartPoleLink-v0",
            entry_point="slk.gym:CartPoleLinkEnv",
            vector_entry_point="slk.gym:CartPoleLinkVecEnv",
        )


_register_gym()

__all__ = [
    "CartPole",
    "DecodedMpc",
    "FileError",
    "InvalidValue",
    "Link",
    "LinkedPlants",
    "Model",
    "Mpc",
    "SlkError",
    "__version__",
    "default_config",
    "experiment",
    "fit_state_model",
    "lqr_gain",
    "quick_config",
    "simulate",
    "stl",
    "train",
]
