"""The registry of the numbers that README.md and docs/ quote (``docs/numbers.toml``).

Each entry names a page, the text on it that holds the number (so that a check can find
it), the number as printed, its value, the precision it is printed with, and where it
comes from: a command of the package whose ``--json`` output holds it at ``key``, or a
function (``"module:function"`` of the package, or ``"examples/FILE.py:function"``)
that returns a mapping holding it at ``key``.

Two checks use it (``tests/test_numbers.py``):

* :func:`check_page` (fast): the text is on its page, the printed number is in the text,
  and the registered value prints as that number. A number changed by hand on a page or
  in the registry fails it.
* :func:`recompute` and :func:`agrees` (slow): the number recomputed by its source
  agrees with the printed one at the printed precision (``digits`` significant
  digits or ``decimals`` decimals: the recomputed value rounds to the printed one), or
  lies in the registered ``band`` (statistics of noisy studies, whose band the page
  states), or below the registered ``bound``.

Timings are not registered: they come from one ``bench --json`` file,
``docs/performance_bench.json`` (docs/performance.md).
"""

from __future__ import annotations

import functools
import importlib
import importlib.util
import json
import math
import shlex
import subprocess
import sys
import tomllib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = ["Number", "agrees", "check_page", "load_registry", "recompute"]


@dataclass(frozen=True)
class Number:
    """One registered number.

    Attributes
    ----------
    id : str
        Unique name.
    page : str
        File that quotes it, relative to the repository root (``README.md``, ``docs/...``).
    text : str
        Text on the page that holds the number, exactly as printed.
    printed : str
        The number as printed (a substring of ``text``); a sign, digits, a point and an
        exponent.
    value : float
        The registered value (the printed number, or the centre of ``band``).
    digits, decimals : int or None
        Printed precision: significant digits, or decimals. One of the two (or a band
        or a bound).
    band : (float, float) or None
        Allowed range of a statistic of a noisy study, stated on the page.
    bound : float or None
        The recomputed value must not exceed it (a number quoted as "below ...").
    source : str
        ``"cmd:butterfly-robot ARGS"`` (its stdout is JSON) or ``"module:function"`` /
        ``"examples/FILE.py:function"`` (returns a mapping).
    key : str
        Dotted path into the source's output; integers index lists.
    scale : float
        Factor from the source's unit to the printed one (1000 for N m -> mN m).
    absolute : bool
        Compare the absolute value (a number printed as ``|x|``).
    """

    id: str
    page: str
    text: str
    printed: str
    value: float
    source: str
    key: str
    digits: int | None = None
    decimals: int | None = None
    band: tuple[float, float] | None = None
    bound: float | None = None
    scale: float = 1.0
    absolute: bool = False

    @property
    def tolerance(self) -> float:
        """Half a unit of the last printed digit (0 for a band or a bound)."""
        if self.decimals is not None:
            return 0.5 * 10.0 ** (-self.decimals)
        if self.digits is not None:
            if self.value == 0:
                return 0.0
            exponent = math.floor(math.log10(abs(self.value)))
            return 0.5 * 10.0 ** (exponent - self.digits + 1)
        return 0.0


_FIELDS = {
    "id",
    "page",
    "text",
    "printed",
    "value",
    "source",
    "key",
    "digits",
    "decimals",
    "band",
    "bound",
    "scale",
    "absolute",
}


def load_registry(path: str | Path) -> list[Number]:
    """Read ``docs/numbers.toml`` (its ``[[number]]`` tables) into :class:`Number` s.

    Raises
    ------
    ValueError
        An unknown or missing field, a duplicate id, or not exactly one precision.
    """
    with open(path, "rb") as f:
        data = tomllib.load(f)
    out: list[Number] = []
    seen: set[str] = set()
    for i, raw in enumerate(data.get("number", [])):
        unknown = set(raw) - _FIELDS
        if unknown:
            raise ValueError(f"{path}: number {i} has unknown fields {sorted(unknown)}")
        name = raw.get("id", f"#{i}")
        if name in seen:
            raise ValueError(f"{path}: id {name!r} appears twice; give each number its own id")
        seen.add(name)
        kinds = [k for k in ("digits", "decimals", "band", "bound") if k in raw]
        if len(kinds) != 1:
            raise ValueError(
                f"{path}: number {name!r} needs exactly one of digits, decimals, band, "
                f"bound; got {kinds}"
            )
        try:
            band = raw.get("band")
            out.append(
                Number(
                    id=str(raw["id"]),
                    page=str(raw["page"]),
                    text=str(raw["text"]),
                    printed=str(raw["printed"]),
                    value=float(raw["value"]),
                    source=str(raw["source"]),
                    key=str(raw["key"]),
                    digits=raw.get("digits"),
                    decimals=raw.get("decimals"),
                    band=None if band is None else (float(band[0]), float(band[1])),
                    bound=None if "bound" not in raw else float(raw["bound"]),
                    scale=float(raw.get("scale", 1.0)),
                    absolute=bool(raw.get("absolute", False)),
                )
            )
        except KeyError as exc:
            raise ValueError(f"{path}: number {name!r} lacks the field {exc.args[0]!r}") from None
    return out


def check_page(number: Number, root: str | Path) -> list[str]:
    """What is wrong with ``number`` on its page (an empty list if nothing).

    The text must be on the page, the printed number in the text, and the registered
    value must print as that number (to half a unit of its last digit), or lie in its
    band or at its bound.
    """
    problems = []
    page = Path(root) / number.page
    if not page.is_file():
        return [f"{number.id}: the page {number.page} does not exist"]
    content = " ".join(page.read_text(encoding="utf-8").split())
    if " ".join(number.text.split()) not in content:
        problems.append(f"{number.id}: {number.text!r} is not on {number.page}")
    if number.printed not in number.text:
        problems.append(f"{number.id}: the printed {number.printed!r} is not in its text")
    try:
        printed = float(number.printed.replace(" ", "").replace("\u2009", ""))
    except ValueError:
        return [*problems, f"{number.id}: {number.printed!r} is not a number"]
    if number.band is not None:
        lo, hi = number.band
        if not lo <= number.value <= hi:
            problems.append(f"{number.id}: value {number.value} outside its band {number.band}")
    elif number.bound is not None:
        if printed != number.bound:
            problems.append(f"{number.id}: printed {printed} is not the bound {number.bound}")
    elif abs(printed - number.value) > number.tolerance * (1 + 1e-9):
        problems.append(f"{number.id}: value {number.value} does not print as {number.printed}")
    return problems


@functools.cache
def _command(args: str, root: str) -> Any:
    exe = Path(sys.executable).with_name("butterfly-robot")
    argv = shlex.split(args)
    if argv[0] == "butterfly-robot":
        argv = (
            [str(exe), *argv[1:]]
            if exe.exists()
            else [sys.executable, "-m", "butterfly_robot", *argv[1:]]
        )
    done = subprocess.run(argv, capture_output=True, text=True, check=False, cwd=root)
    if done.returncode not in (0, 1):
        raise RuntimeError(f"`{args}` exited {done.returncode}: {done.stderr[-2000:]}")
    return json.loads(done.stdout)


@functools.cache
def _function(spec: str, root: str) -> Any:
    where, _, name = spec.rpartition(":")
    if where.endswith(".py"):
        path = Path(root) / where
        mod_spec = importlib.util.spec_from_file_location(path.stem, path)
        if mod_spec is None or mod_spec.loader is None:
            raise ValueError(f"source {spec!r}: cannot load {path}")
        module = importlib.util.module_from_spec(mod_spec)
        sys.modules[path.stem] = module
        mod_spec.loader.exec_module(module)
    else:
        module = importlib.import_module(where)
    fn: Callable[[], Any] = getattr(module, name)
    return fn()


def _at(data: Any, key: str) -> Any:
    # Mapping keys may hold dots ("q_I = 0.1"): take the longest matching prefix.
    parts = key.split(".")
    while parts:
        if isinstance(data, Mapping):
            for n in range(len(parts), 0, -1):
                name = ".".join(parts[:n])
                if name in data:
                    data, parts = data[name], parts[n:]
                    break
            else:
                raise KeyError(key)
        elif isinstance(data, Sequence) and not isinstance(data, str):
            data, parts = data[int(parts[0])], parts[1:]
        else:
            raise KeyError(key)
    return data


def recompute(number: Number, root: str | Path) -> float:
    """The number recomputed by its source, in the printed unit (``scale`` applied).

    ``root`` is the repository root (examples are loaded from it, commands run in it).
    """
    if number.source.startswith("cmd:"):
        data = _command(number.source[4:].strip(), str(root))
    else:
        data = _function(number.source, str(root))
    value = float(_at(data, number.key)) * number.scale
    return abs(value) if number.absolute else value


def agrees(number: Number, value: float) -> bool:
    """``value`` (recomputed) agrees with the printed number at its printed precision."""
    if number.band is not None:
        return number.band[0] <= value <= number.band[1]
    if number.bound is not None:
        return value <= number.bound
    printed = float(number.printed.replace(" ", ""))
    return abs(value - printed) <= number.tolerance * (1 + 1e-9)


def bench_model() -> dict[str, float]:
    """The bench's numbers that are not times: the right-hand sides of the 30 s
    stabilized run (native) and the package's agreement with the reference over the
    first period of the 5 s open-loop run (rad), as ``butterfly-robot bench`` computes
    them (:func:`butterfly_robot.perf.run_bench`), without the timing."""
    import numpy as np
    from scipy.integrate import solve_ivp

    from butterfly_robot import Robot, SineVHC
    from butterfly_robot.config import RobotConfig
    from butterfly_robot.perf import RTOL, _stabilized_run, load_reference
    from butterfly_robot.planning import ReducedDynamics, plan
    from butterfly_robot.planning.reduced import on_constraint
    from butterfly_robot.simulation import FeedForward, SimulationOptions, simulate

    ref = load_reference()
    robot = Robot()
    reduced = ReducedDynamics(robot.dynamics, SineVHC(0.49))
    opts = SimulationOptions(duration=5.0, rtol=RTOL, atol=RTOL, compiled=True)
    pkg = simulate(
        robot, FeedForward(reduced), on_constraint(reduced, 0.0, 4.3), opts, reduced=reduced
    )
    rs = solve_ivp(
        ref.rhs,
        (0.0, 5.0),
        ref.launch(4.3),
        method="DOP853",
        rtol=RTOL,
        atol=RTOL,
        dense_output=True,
    )
    orbit = plan(RobotConfig()).orbit
    if orbit is None:
        raise RuntimeError("the default configuration has no orbit: the first period is undefined")
    mask = pkg.t <= orbit.period  # s, the orbit's period in time
    pkg_phi = robot.dynamics.to_internal(pkg.states[mask])[:, 1]
    agreement = float(np.max(np.abs(rs.sol(pkg.t[mask])[1] - pkg_phi)))
    return {
        "first_period_agreement_rad": agreement,
        "stabilized_30s_rhs_evaluations": float(
            _stabilized_run(30.0, compiled=True).rhs_evaluations
        ),
    }
