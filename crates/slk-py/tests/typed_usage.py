"""Type-checked by `mypy --strict` in CI: the stubs describe what a user writes."""

import numpy as np
import numpy.typing as npt

import slk


def one_step(model: slk.Model, x: npt.NDArray[np.float64], u: float) -> npt.NDArray[np.float64]:
    z = model.encode(x)
    return model.decode(model.predict(z, np.array([u])))


def rule_margin(trace: dict[str, npt.NDArray[np.float64]]) -> float:
    f: slk.stl.Formula = slk.stl.parse("always[0,5](x > 0)")
    return float(f.robustness(trace)[0])


def lost_share(link: slk.Link, n: int) -> float:
    return float(1.0 - link.sample_losses(n).mean())
