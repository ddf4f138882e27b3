"""Where compiled libraries are cached (no heavy imports: the CLI's help text needs it)."""

from __future__ import annotations

import os
from pathlib import Path

from butterfly_robot._version import __version__

__all__ = ["cache_location"]


def cache_location() -> Path:
    """Where the compiled libraries of this version go (not created)."""
    env = os.environ.get("BUTTERFLY_ROBOT_CACHE")
    if env:
        base = Path(env)
    else:
        xdg = os.environ.get("XDG_CACHE_HOME")
        base = (Path(xdg) if xdg else Path.home() / ".cache") / "butterfly-robot"
    return base / __version__
