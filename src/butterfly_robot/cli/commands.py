"""Sub-commands beyond ``geometry`` (planning, simulation)."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from typing import Any


def register(sub: Any, common: Callable[[argparse.ArgumentParser], None]) -> None:
    """Add the sub-commands to the ``sub`` parsers."""
