"""Field validation for the frozen config dataclasses.

Every config raises ``ValueError`` naming the offending field and its valid range, so that a
user sees ``TerrainConfig.amplitude = -0.1: must be in [0, 0.2] m`` instead of a traceback from
deep inside NumPy or MuJoCo.
"""

from __future__ import annotations

import math
from collections.abc import Iterable


def check_range(
    owner: str,
    field: str,
    value: float,
    lo: float = -math.inf,
    hi: float = math.inf,
    unit: str = "",
    lo_open: bool = False,
    hi_open: bool = False,
) -> None:
    """Raise ``ValueError`` unless ``lo <= value <= hi`` (or strict, per the ``*_open`` flags)."""
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and not math.isnan(value)
    if ok:
        ok = (value > lo if lo_open else value >= lo) and (value < hi if hi_open else value <= hi)
    if not ok:
        left = "(" if lo_open else "["
        right = ")" if hi_open else "]"
        suffix = f" {unit}" if unit else ""
        raise ValueError(f"{owner}.{field} = {value!r}: must be in {left}{lo:g}, {hi:g}{right}{suffix}")


def check_choice(owner: str, field: str, value: object, choices: Iterable[object]) -> None:
    """Raise ``ValueError`` unless ``value`` is one of ``choices``, listing the valid names."""
    choices = tuple(choices)
    if value not in choices:
        names = ", ".join(repr(c) for c in choices)
        raise ValueError(f"{owner}.{field} = {value!r}: must be one of {names}")
