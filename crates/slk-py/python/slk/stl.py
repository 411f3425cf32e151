"""Signal temporal logic: ``parse`` a formula, then evaluate robustness on numpy signals.

>>> import numpy as np, slk
>>> f = slk.stl.parse("always[0,2](x > 0)")
>>> f.robustness({"x": np.array([1.0, 2.0, 0.5, 3.0])}).tolist()
[0.5, 0.5, 0.5, 3.0]
"""

from slk._slk import Formula, Monitor, parse

__all__ = ["Formula", "Monitor", "parse"]
