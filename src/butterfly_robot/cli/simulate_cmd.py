"""The ``simulate`` sub-command."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from typing import Any


def register(sub: Any, common: Callable[[argparse.ArgumentParser], None]) -> None:
    """Add ``simulate`` (filled in by the simulation package)."""
