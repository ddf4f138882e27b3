"""Validation of numeric inputs: one rule for configs, options and API arguments.

A number is any real, non-boolean scalar: Python ``int`` and ``float``, NumPy scalars
(``np.float32(4.0)``) and 0-d arrays. Booleans are refused everywhere (TOML's
``b = false`` is not a length). Each error names the setting, its unit, the value and
what is allowed.
"""

from __future__ import annotations

import math
import numbers
import operator
from typing import Any

import numpy as np

from butterfly_robot.errors import ConfigError

__all__ = ["integer", "real", "run_switches"]


def _allowed(lo: float | None, hi: float | None, lo_open: bool, hi_open: bool) -> str:
    parts = []
    if lo is not None:
        parts.append(f"{'>' if lo_open else '>='} {lo:g}")
    if hi is not None:
        parts.append(f"{'<' if hi_open else '<='} {hi:g}")
    return " and ".join(parts)


def real(
    key: str,
    value: Any,
    unit: str = "",
    *,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
    hi_open: bool = False,
    error: type[ValueError] = ConfigError,
    label: str | None = None,
) -> float:
    """``value`` as a finite ``float`` in the given range, or ``error`` naming ``key``.

    ``lo``/``hi`` bound the value (inclusive unless ``lo_open``/``hi_open``); ``label``
    replaces `` `key` `` in the message (to name every spelling of a setting).
    """
    who = label or f"`{key}`"
    if isinstance(value, np.ndarray) and value.ndim == 0:
        value = value[()]
    rng = _allowed(lo, hi, lo_open, hi_open)
    what = f"a finite number{f' {rng}' if rng else ''}{f' ({unit})' if unit else ''}"
    if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Real):
        raise error(f"{who} must be {what}, got {value!r} of type {type(value).__name__}")
    v = float(value)
    if (
        not math.isfinite(v)
        or (lo is not None and (v <= lo if lo_open else v < lo))
        or (hi is not None and (v >= hi if hi_open else v > hi))
    ):
        raise error(f"{who} must be {what}, got {value!r}")
    return v


def integer(
    key: str,
    value: Any,
    *,
    lo: int | None = None,
    hi: int | None = None,
    error: type[ValueError] = ConfigError,
    label: str | None = None,
) -> int:
    """``value`` as an ``int`` in ``[lo, hi]``; a float with a fraction (4.5) is refused."""
    who = label or f"`{key}`"
    rng = _allowed(lo, hi, False, False)
    what = f"a whole number{f' {rng}' if rng else ''}"
    if isinstance(value, bool | np.bool_):
        raise error(f"{who} must be {what}, got {value!r}")
    try:
        v = operator.index(value)
    except TypeError:
        raise error(f"{who} must be {what}, got {value!r} of type {type(value).__name__}") from None
    if (lo is not None and v < lo) or (hi is not None and v > hi):
        raise error(f"{who} must be {what}, got {value!r}")
    return int(v)


def run_switches(options: Any) -> None:
    """Check the switches every run's options share: ``check_contact`` (bool),
    ``progress`` (callable or None) and ``compiled`` (True, False or None)."""
    if not isinstance(options.check_contact, bool):
        raise ValueError(f"`check_contact` must be True or False, got {options.check_contact!r}")
    if options.progress is not None and not callable(options.progress):
        raise ValueError(f"`progress` must be callable or None, got {options.progress!r}")
    if options.compiled not in (None, True, False):
        raise ValueError(f"`compiled` must be True, False or None, got {options.compiled!r}")
