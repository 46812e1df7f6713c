"""The few array operations the task rules use, for one copy (plain floats) or many (NumPy).

:mod:`abts.envs.rules` is written once against this small namespace.  With K copies
it runs on NumPy arrays of shape (K,); with a single copy the same code runs on
Python floats through :data:`scalar`, about 50× cheaper per operation than a
one-element NumPy array, which keeps the single environment's step close to the
cost of SUMO's own step (see ``tools/bench.py``).
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np


def _where(condition, a, b):
    return a if condition else b


scalar = SimpleNamespace(
    cos=math.cos,
    sin=math.sin,
    hypot=math.hypot,
    arctan2=math.atan2,
    abs=abs,
    minimum=min,
    maximum=max,
    where=_where,
    logical_and=lambda a, b: a and b,
    logical_or=lambda a, b: a or b,
    logical_not=lambda a: not a,
    inf=math.inf,
)

array = SimpleNamespace(
    cos=np.cos,
    sin=np.sin,
    hypot=np.hypot,
    arctan2=np.arctan2,
    abs=np.abs,
    minimum=np.minimum,
    maximum=np.maximum,
    where=np.where,
    logical_and=np.logical_and,
    logical_or=np.logical_or,
    logical_not=np.logical_not,
    inf=np.inf,
)
