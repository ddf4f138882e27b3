"""Exceptions raised by the package.

Every error raised on bad input subclasses :class:`ValueError`; every
numerical failure subclasses :class:`RuntimeError`, so callers can catch the
standard families without importing this module.
"""

from __future__ import annotations

__all__ = [
    "ButterflyError",
    "CompilerError",
    "ConfigError",
    "ConvergenceError",
    "FrameGeometryError",
    "MissingExtraError",
    "OutputPathError",
    "VHCError",
]


class ButterflyError(Exception):
    """Base class of every exception raised by ``butterfly_robot``."""


class ConfigError(ButterflyError, ValueError):
    """A parameter or configuration value is missing, of the wrong type or out of range."""


class FrameGeometryError(ButterflyError, ValueError):
    """The frame contour cannot carry the ball (cusp, non-monotone g, delta <= 0, not closed)."""


class VHCError(ButterflyError, ValueError):
    """A virtual holonomic constraint is not admissible (e.g. not one-directional)."""


class OutputPathError(ButterflyError, ValueError):
    """An output path is refused: it exists and the package did not write it, it holds
    the current or home folder, or its parent folder is missing (see ``docs/reliability.md``)."""


class MissingExtraError(ButterflyError, ValueError, ImportError):
    """An option needs an optional dependency that is not installed (the message names
    the extra to install, e.g. ``pip install 'butterfly-robot[dask]'``, and the option's
    default that needs none)."""


class CompilerError(ButterflyError, RuntimeError):
    """The compiled route was asked for (``compiled=True``) and cannot be built or loaded."""


class ConvergenceError(ButterflyError, RuntimeError):
    """An iterative numerical method did not converge."""
