"""Frame contours in polar form.

A frame contour is the closed curve ``delta_vec(phi) = delta(phi) * (sin phi, cos phi)``
in the body frame of the plates (x' right, y' up), with the polar angle ``phi``
measured from the +y' axis, positive towards +x' (clockwise). ``delta`` is in
metres. Every shape here returns ``delta`` as an expression built from CasADi
operations, so the same code serves symbolic differentiation (``casadi.SX``)
and plain floats.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import casadi as ca

from butterfly_robot._checks import real
from butterfly_robot.errors import ConfigError
from butterfly_robot.model.bounds import LENGTH_MAX, LENGTH_MIN

__all__ = [
    "Butterfly",
    "Circle",
    "CustomShape",
    "Ellipse",
    "FourierShape",
    "Shape",
    "shape_from_config",
]


@runtime_checkable
class Shape(Protocol):
    """Protocol of a frame contour ``delta(phi)`` (m) in the package's polar convention."""

    @property
    def name(self) -> str:
        """A label used in summaries."""
        ...

    def delta(self, phi: Any) -> Any:
        """Radius of the contour (m) at polar angle ``phi`` (rad); CasADi-differentiable."""
        ...

    def to_config(self) -> dict[str, Any]:
        """Keys of the ``[frame]`` TOML table that rebuild this shape."""
        ...


def _positive(key: str, value: float) -> float:
    """A length of the contour in ``[LENGTH_MIN, LENGTH_MAX]`` m."""
    return real(key, value, "m", lo=LENGTH_MIN, hi=LENGTH_MAX)


def _store(obj: Any, name: str, value: Any) -> None:
    # Frozen dataclasses keep the validated float, not the caller's type (np.float32, int).
    object.__setattr__(obj, name, value)


@dataclass(frozen=True)
class Butterfly:
    """The butterfly contour ``delta(phi) = a - b cos(2 phi)`` (thesis eq. 3.1).

    Parameters
    ----------
    a, b : float
        Mean radius and modulation (m); ``0 <= b < a``.
    """

    a: float = 0.1095
    b: float = 0.0405
    name: str = "butterfly"

    def __post_init__(self) -> None:
        _store(self, "a", _positive("frame.a", self.a))
        _store(self, "b", real("frame.b", self.b, "m", lo=0.0, hi=LENGTH_MAX))
        if self.b >= self.a:
            raise ConfigError(
                f"`frame.b` = {self.b!r} must be smaller than `frame.a` = {self.a!r}, "
                "otherwise delta = a - b cos(2 phi) is not positive"
            )

    def delta(self, phi: Any) -> Any:
        return self.a - self.b * ca.cos(2 * phi)

    def to_config(self) -> dict[str, Any]:
        return {"shape": "butterfly", "a": self.a, "b": self.b}


@dataclass(frozen=True)
class Circle:
    """A circle of radius ``radius`` (m): ``delta(phi) = radius``."""

    radius: float = 0.1
    name: str = "circle"

    def __post_init__(self) -> None:
        _store(self, "radius", _positive("frame.radius", self.radius))

    def delta(self, phi: Any) -> Any:
        return self.radius + 0 * phi

    def to_config(self) -> dict[str, Any]:
        return {"shape": "circle", "radius": self.radius}


@dataclass(frozen=True)
class Ellipse:
    """An ellipse with semi-axes along x' and y' (m).

    In polar form ``delta(phi) = 1 / sqrt((sin phi / semi_axis_x)^2 + (cos phi / semi_axis_y)^2)``.
    """

    semi_axis_x: float = 0.12
    semi_axis_y: float = 0.08
    name: str = "ellipse"

    def __post_init__(self) -> None:
        _store(self, "semi_axis_x", _positive("frame.semi_axis_x", self.semi_axis_x))
        _store(self, "semi_axis_y", _positive("frame.semi_axis_y", self.semi_axis_y))

    def delta(self, phi: Any) -> Any:
        return 1.0 / ca.sqrt(
            (ca.sin(phi) / self.semi_axis_x) ** 2 + (ca.cos(phi) / self.semi_axis_y) ** 2
        )

    def to_config(self) -> dict[str, Any]:
        return {
            "shape": "ellipse",
            "semi_axis_x": self.semi_axis_x,
            "semi_axis_y": self.semi_axis_y,
        }


@dataclass(frozen=True)
class FourierShape:
    """Polar Fourier series ``delta(phi) = c0 + sum_k c_k cos(2 k phi)`` (m)."""

    coefficients: tuple[float, ...] = (0.1095, -0.0405)
    name: str = "fourier"

    def __post_init__(self) -> None:
        coeffs = self.coefficients
        if not isinstance(coeffs, tuple | list) or len(coeffs) == 0:
            raise ConfigError(
                f"`frame.coefficients` must be a non-empty list of numbers, got {coeffs!r}"
            )
        for i, c in enumerate(coeffs):
            if not isinstance(c, int | float) or isinstance(c, bool) or not math.isfinite(float(c)):
                raise ConfigError(f"`frame.coefficients[{i}]` must be a finite number, got {c!r}")
            real(f"frame.coefficients[{i}]", c, "m", lo=-LENGTH_MAX, hi=LENGTH_MAX)
        object.__setattr__(self, "coefficients", tuple(float(c) for c in coeffs))
        _positive("frame.coefficients[0]", self.coefficients[0])

    def delta(self, phi: Any) -> Any:
        out: Any = self.coefficients[0] + 0 * phi
        for k, c in enumerate(self.coefficients[1:], start=1):
            out = out + c * ca.cos(2 * k * phi)
        return out

    def to_config(self) -> dict[str, Any]:
        return {"shape": "fourier", "coefficients": list(self.coefficients)}


@dataclass(frozen=True)
class CustomShape:
    """Any user contour ``delta(phi)`` (m) written with CasADi operations.

    Parameters
    ----------
    function : callable
        ``function(phi)`` returning the radius; it is called with a
        ``casadi.SX`` symbol, so use ``casadi.cos`` etc., not ``numpy.cos``.
        It must be 2 pi periodic (a closed contour); this is checked when the
        geometry is built.
    name : str
        A label used in summaries.
    """

    function: Callable[[Any], Any]
    name: str = "custom"

    def __post_init__(self) -> None:
        if not callable(self.function):
            raise ConfigError(f"`function` must be callable, got {self.function!r}")

    def delta(self, phi: Any) -> Any:
        return self.function(phi)

    def to_config(self) -> dict[str, Any]:
        raise ConfigError(
            "a CustomShape cannot be written to TOML; approximate it by a `fourier` shape "
            "or keep it in Python code"
        )


_SHAPE_KEYS: dict[str, tuple[str, ...]] = {
    "butterfly": ("a", "b"),
    "circle": ("radius",),
    "ellipse": ("semi_axis_x", "semi_axis_y"),
    "fourier": ("coefficients",),
}


def shape_from_config(table: dict[str, Any]) -> Shape:
    """Build a shape from the shape keys of a ``[frame]`` table.

    Parameters
    ----------
    table : dict
        The ``[frame]`` table without ``inertia``; ``shape`` defaults to ``"butterfly"``.

    Raises
    ------
    ConfigError
        Unknown shape, a key that does not belong to the shape, or a bad value.
    """
    kind = table.get("shape", "butterfly")
    if kind not in _SHAPE_KEYS:
        raise ConfigError(
            f"`frame.shape` = {kind!r} is not known; use one of {sorted(_SHAPE_KEYS)}"
        )
    allowed = _SHAPE_KEYS[kind]
    extra = sorted(set(table) - set(allowed) - {"shape"})
    if extra:
        raise ConfigError(
            f"`frame.{extra[0]}` is not a key of shape {kind!r}; allowed keys: {', '.join(allowed)}"
        )
    kwargs = {k: table[k] for k in allowed if k in table}
    if kind == "butterfly":
        return Butterfly(**kwargs)
    if kind == "circle":
        return Circle(**kwargs)
    if kind == "ellipse":
        return Ellipse(**kwargs)
    if "coefficients" in kwargs and isinstance(kwargs["coefficients"], list):
        kwargs["coefficients"] = tuple(kwargs["coefficients"])
    return FourierShape(**kwargs)
