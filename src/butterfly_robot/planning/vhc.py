"""Virtual holonomic constraints ``theta = Theta(varphi)``.

Every family returns ``Theta`` as a CasADi-differentiable expression, so
``Theta'`` and ``Theta''`` are exact. A one-directional rolling VHC satisfies
``Theta(varphi + pi) = Theta(varphi) + pi``; :func:`check_one_directional` verifies it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import casadi as ca
import numpy as np

from butterfly_robot._checks import real
from butterfly_robot.errors import ConfigError, VHCError

__all__ = [
    "VHC",
    "AtanVHC",
    "CustomVHC",
    "FourierVHC",
    "SineVHC",
    "check_one_directional",
    "vhc_from_config",
]

#: Tolerance (rad) on ``Theta(varphi + pi) - Theta(varphi) - pi``.
PERIODICITY_TOL = 1e-10


@runtime_checkable
class VHC(Protocol):
    """Protocol of a VHC: ``theta(varphi)`` is the constrained frame angle (rad)."""

    @property
    def name(self) -> str:
        """A label used in summaries."""
        ...

    def theta(self, varphi: Any) -> Any: ...

    def to_config(self) -> dict[str, Any]: ...


def _finite(key: str, value: object) -> float:
    return real(key, value)


def _finite_tuple(key: str, values: object) -> tuple[float, ...]:
    if not isinstance(values, list | tuple) or len(values) == 0:
        raise ConfigError(f"`{key}` must be a non-empty list of numbers, got {values!r}")
    return tuple(_finite(f"{key}[{i}]", v) for i, v in enumerate(values))


@dataclass(frozen=True)
class SineVHC:
    """``Theta = varphi - c sin(2 varphi)`` (thesis eq. 4.26)."""

    c: float = 0.49
    name: str = "sine"

    def __post_init__(self) -> None:
        _finite("vhc.c", self.c)

    def theta(self, varphi: Any) -> Any:
        return varphi - self.c * ca.sin(2 * varphi)

    def to_config(self) -> dict[str, Any]:
        return {"family": "sine", "c": self.c}


@dataclass(frozen=True)
class FourierVHC:
    """``Theta = varphi + sum_k c_k sin(2 k varphi)``, ``k = 1, 2, ...``."""

    coefficients: tuple[float, ...] = (-0.49,)
    name: str = "fourier"

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "coefficients", _finite_tuple("vhc.coefficients", self.coefficients)
        )

    def theta(self, varphi: Any) -> Any:
        out: Any = varphi
        for k, c in enumerate(self.coefficients, start=1):
            out = out + c * ca.sin(2 * k * varphi)
        return out

    def to_config(self) -> dict[str, Any]:
        return {"family": "fourier", "coefficients": list(self.coefficients)}


@dataclass(frozen=True)
class AtanVHC:
    """``Theta = varphi - k0 atan(sum_i k_i sin(2 i varphi))`` (a form used on the real robot)."""

    k0: float = 1.007
    k: tuple[float, ...] = (0.640, 0.251, 0.116)
    name: str = "atan"

    def __post_init__(self) -> None:
        _finite("vhc.k0", self.k0)
        object.__setattr__(self, "k", _finite_tuple("vhc.k", self.k))

    def theta(self, varphi: Any) -> Any:
        s: Any = 0
        for i, ki in enumerate(self.k, start=1):
            s = s + ki * ca.sin(2 * i * varphi)
        return varphi - self.k0 * ca.atan(s)

    def to_config(self) -> dict[str, Any]:
        return {"family": "atan", "k0": self.k0, "k": list(self.k)}


@dataclass(frozen=True)
class CustomVHC:
    """A user constraint ``function(varphi)`` written with CasADi operations.

    ``one_directional=False`` allows constraints without the ``pi`` shift
    (e.g. for oscillations); planning then reports no rolling orbit period.
    """

    function: Callable[[Any], Any]
    one_directional: bool = True
    name: str = "custom"

    def theta(self, varphi: Any) -> Any:
        return self.function(varphi)

    def to_config(self) -> dict[str, Any]:
        raise ConfigError("a CustomVHC cannot be written to TOML; use the `fourier` family")


def check_one_directional(vhc: VHC, points: int = 257) -> None:
    """Raise :class:`VHCError` unless ``Theta(varphi + pi) = Theta(varphi) + pi``."""
    v = ca.SX.sym("v")
    f = ca.Function("theta", [v], [vhc.theta(v)])
    grid = np.linspace(0.0, np.pi, points).reshape(1, -1)
    err = np.asarray(f(grid + np.pi)) - np.asarray(f(grid)) - np.pi
    worst = float(np.max(np.abs(err)))
    if not math.isfinite(worst) or worst > PERIODICITY_TOL:
        i = int(np.argmax(np.abs(err)))
        raise VHCError(
            "the VHC is not one-directional: Theta(varphi + pi) - Theta(varphi) - pi = "
            f"{err.ravel()[i]:.3g} rad at varphi = {grid.ravel()[i]:.4f} rad; use a family of "
            "the form varphi + (pi-periodic terms), or CustomVHC(..., one_directional=False)"
        )


_FAMILY_KEYS: dict[str, tuple[str, ...]] = {
    "sine": ("c",),
    "fourier": ("coefficients",),
    "atan": ("k0", "k"),
}


def vhc_from_config(table: dict[str, Any]) -> VHC:
    """Build a VHC from a ``[vhc]`` table (``family`` defaults to ``"sine"``)."""
    family = table.get("family", "sine")
    if family not in _FAMILY_KEYS:
        raise ConfigError(
            f"`vhc.family` = {family!r} is not known; use one of {sorted(_FAMILY_KEYS)}"
        )
    allowed = _FAMILY_KEYS[family]
    extra = sorted(set(table) - set(allowed) - {"family"})
    if extra:
        raise ConfigError(
            f"`vhc.{extra[0]}` is not a key of family {family!r}; allowed: {', '.join(allowed)}"
        )
    kw = {k: table[k] for k in allowed if k in table}
    if family == "sine":
        return SineVHC(**kw)
    if family == "fourier":
        return FourierVHC(**kw)
    return AtanVHC(**kw)
