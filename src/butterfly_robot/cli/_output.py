"""What the commands print: JSON, aligned tables, progress on stderr."""

from __future__ import annotations

import json
import sys
from typing import Any

__all__ = ["Progress", "print_json", "print_summary", "print_table"]


def print_json(data: dict[str, Any]) -> None:
    """One strict-JSON object on stdout (NaN as null)."""
    from butterfly_robot.io import to_jsonable

    print(json.dumps(to_jsonable(data), indent=2, allow_nan=False))


def print_table(title: str, data: dict[str, Any]) -> None:
    """``title``, then one aligned ``key  value`` line per entry."""
    print(title)
    width = max(len(k) for k in data)
    for k, v in data.items():
        if isinstance(v, float):
            v = f"{v:.6g}"
        print(f"  {k:<{width}}  {v}")


def print_summary(summary: dict[str, Any], as_json: bool) -> None:
    """A run's summary as JSON or as aligned lines."""
    if as_json:
        print_json(summary)
        return
    for k, v in summary.items():
        if isinstance(v, dict):
            v = ", ".join(
                f"{kk} {vv:.3g}" if isinstance(vv, float) else f"{kk} {vv}" for kk, vv in v.items()
            )
        print(f"  {k:<34} {v:.6g}" if isinstance(v, float) else f"  {k:<34} {v}")


class Progress:
    """Progress on stderr, shown only once a run has taken more than a second."""

    def __init__(self, label: str = "simulating") -> None:
        self.shown = False
        self.label = label

    def __call__(self, done: float, total: float) -> None:
        self.shown = True
        print(f"\r{self.label}: {done:8.3f} / {total:g}", end="", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.shown:
            print(file=sys.stderr)
