"""Immutable simulation results and their files (CSV, NPZ, JSON metadata; no pickles)."""

from __future__ import annotations

import csv
import io
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from butterfly_robot.io import atomic_write, atomic_write_json, atomic_write_text

__all__ = ["STATUSES", "Event", "SimulationResult", "TickSamples"]

FloatArray = NDArray[np.float64]

#: Every status a run can end with.
STATUSES = ("completed", "contact_lost", "slipped", "torque_limit", "singular", "failed")

#: Time series stored in the files, with units in the names.
SERIES = (
    ("t_s", "t"),
    ("theta_rad", "theta"),
    ("varphi_rad", "varphi"),
    ("theta_dot_rad_s", "theta_dot"),
    ("varphi_dot_rad_s", "varphi_dot"),
    ("u_Nm", "u"),
    ("normal_force_N", "normal_force"),
    ("friction_force_N", "friction_force"),
    ("energy_J", "energy"),
    ("vhc_error_rad", "vhc_error"),
    ("integral_of_motion_error_rad2_s2", "iom_error"),
)


#: The per-tick samples in the NPZ file (beside the uniform series, their own length).
TICK_SERIES = (
    ("tick_t_s", "t"),
    ("tick_theta_rad", "theta"),
    ("tick_varphi_rad", "varphi"),
    ("tick_theta_dot_rad_s", "theta_dot"),
    ("tick_varphi_dot_rad_s", "varphi_dot"),
    ("tick_u_Nm", "u"),
    ("tick_normal_force_N", "normal_force"),
    ("tick_friction_force_N", "friction_force"),
)


@dataclass(frozen=True, eq=False)
class TickSamples:
    """What a sampled loop saw at every control tick (the realistic loop).

    Attributes
    ----------
    t : ndarray, shape (M,)
        Tick times (s) of the end of the run stored at every tick (the verdict's last
        period, with margin); empty if the run ended before that stretch.
    states : ndarray, shape (M, 4)
        ``(theta, varphi, theta_dot, varphi_dot)`` at those ticks.
    u, normal_force, friction_force : ndarray, shape (M,)
        Torque held over the period that ends at the tick (N m), contact forces (N).
    friction_need : float
        Largest ``|F_s| / F_n`` over every tick of the whole run; ``inf`` if ``F_n <= 0``
        at some tick.
    """

    t: FloatArray
    states: FloatArray
    u: FloatArray
    normal_force: FloatArray
    friction_force: FloatArray
    friction_need: float

    def __post_init__(self) -> None:
        for name in ("t", "states", "u", "normal_force", "friction_force"):
            getattr(self, name).setflags(write=False)

    def _series(self) -> dict[str, FloatArray]:
        src = {
            "t": self.t,
            "theta": self.states[:, 0],
            "varphi": self.states[:, 1],
            "theta_dot": self.states[:, 2],
            "varphi_dot": self.states[:, 3],
            "u": self.u,
            "normal_force": self.normal_force,
            "friction_force": self.friction_force,
        }
        return {col: src[attr] for col, attr in TICK_SERIES}


@dataclass(frozen=True)
class Event:
    """Something that happened during a run, located by root finding.

    ``kind`` is one of ``contact_lost``, ``slipped``, ``torque_limit``, ``singular``,
    ``vhc_error_0p1_rad`` (flag only); ``state`` is the public state there.
    """

    kind: str
    t: float
    state: tuple[float, ...]

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "t_s": self.t, "state": list(self.state)}


@dataclass(frozen=True, eq=False)
class SimulationResult:
    """Outcome of one simulation.

    Attributes
    ----------
    status : str
        One of :data:`STATUSES`; ``success`` is ``status == "completed"``.
    message : str
        What happened, for a human.
    t : ndarray, shape (N,)
        Sample times (s); the last sample is the end of the run (event or final time).
    states : ndarray, shape (N, 4)
        ``(theta, varphi, theta_dot, varphi_dot)``, angles unwrapped.
    u, normal_force, friction_force, energy : ndarray, shape (N,)
        N m, N, N, J.
    vhc_error, iom_error : ndarray, shape (N,)
        ``theta - Theta(varphi)`` (rad) and the integral of motion (rad^2/s^2); NaN
        when the run has no VHC.
    events : tuple of Event
    rhs_evaluations : int
    wall_time : float
        Seconds.
    metadata : dict
        Parameters, controller, solver and tolerances, package version (JSON-ready).
    measurements : butterfly_robot.logs.RecordedRun or None
        What the controller received and sent at every tick (realistic loop with
        ``record_measurements``); saved as ``<stem>_measurements.csv``.
    ticks : TickSamples or None
        The sampled loop's end at every control tick and its friction need over every
        tick (the realistic loop); the verdict judges on them. Saved in the NPZ file as
        the ``tick_*`` arrays, beside the uniform series.
    """

    status: str
    message: str
    t: FloatArray
    states: FloatArray
    u: FloatArray
    normal_force: FloatArray
    friction_force: FloatArray
    energy: FloatArray
    vhc_error: FloatArray
    iom_error: FloatArray
    events: tuple[Event, ...] = ()
    rhs_evaluations: int = 0
    wall_time: float = 0.0
    metadata: dict[str, Any] = field(default_factory=dict)
    measurements: Any = None
    ticks: TickSamples | None = None

    def __post_init__(self) -> None:
        if self.status not in STATUSES:
            raise ValueError(f"`status` must be one of {STATUSES}, got {self.status!r}")
        for name in ("t", "states", "u", "normal_force", "friction_force", "energy"):
            arr = getattr(self, name)
            arr.setflags(write=False)

    @property
    def success(self) -> bool:
        return self.status == "completed"

    @property
    def theta(self) -> FloatArray:
        return self.states[:, 0]

    @property
    def varphi(self) -> FloatArray:
        return self.states[:, 1]

    @property
    def theta_dot(self) -> FloatArray:
        return self.states[:, 2]

    @property
    def varphi_dot(self) -> FloatArray:
        return self.states[:, 3]

    @property
    def t_end(self) -> float:
        return float(self.t[-1])

    @property
    def revolutions(self) -> float:
        """Revolutions of the ball around the frame, ``(varphi_end - varphi_0) / 2 pi``."""
        return float((self.varphi[-1] - self.varphi[0]) / (2 * math.pi))

    @property
    def energy_drift_rel(self) -> float:
        """``max |E - E_0| / |E_0|``."""
        e0 = self.energy[0]
        return float(np.max(np.abs(self.energy - e0)) / abs(e0)) if e0 != 0 else math.nan

    def first_event(self, kind: str) -> Event | None:
        return next((e for e in self.events if e.kind == kind), None)

    def summary(self) -> dict[str, Any]:
        """Key numbers (units in the keys), as printed by ``simulate --json``."""
        flag = self.first_event("vhc_error_0p1_rad")
        lost = self.first_event("contact_lost")
        return {
            "status": self.status,
            "message": self.message,
            "t_end_s": self.t_end,
            "revolutions": self.revolutions,
            "vhc_error_exceeds_0p1_rad_at_s": flag.t if flag else None,
            "lost_contact_at_s": lost.t if lost else None,
            "torque_peak_Nm": float(np.max(np.abs(self.u))),
            "normal_force_min_N": float(np.min(self.normal_force)),
            # Energy is conserved only without torque; with u != 0 the drift means nothing.
            "energy_drift_rel": self.energy_drift_rel if not np.any(self.u) else None,
            "vhc_error_final_rad": float(self.vhc_error[-1]),
            "rhs_evaluations": self.rhs_evaluations,
            "wall_time_s": self.wall_time,
            **(
                {"friction_need_per_tick": self.ticks.friction_need}
                if self.ticks is not None
                else {}
            ),
            **self.metadata.get("verdict", {}),
            "events": [e.to_dict() for e in self.events],
        }

    def _series(self) -> dict[str, FloatArray]:
        src = {
            "t": self.t,
            "theta": self.theta,
            "varphi": self.varphi,
            "theta_dot": self.theta_dot,
            "varphi_dot": self.varphi_dot,
            "u": self.u,
            "normal_force": self.normal_force,
            "friction_force": self.friction_force,
            "energy": self.energy,
            "vhc_error": self.vhc_error,
            "iom_error": self.iom_error,
        }
        return {col: src[attr] for col, attr in SERIES}

    def save(self, folder: str | os.PathLike[str], stem: str = "run") -> dict[str, Path]:
        """Write ``stem.csv``, ``stem.npz`` and ``stem.json`` (metadata) into ``folder``.

        ``folder`` must exist. Each file is written under a temporary name and moved
        into place when complete; an existing file is never replaced
        (:class:`~butterfly_robot.errors.OutputPathError`). Returns the paths by kind.
        """
        from butterfly_robot.io import check_new_file

        out = Path(folder)
        if not out.is_dir():
            out.mkdir()  # one level only: the parent must exist
        series = self._series()
        paths = {
            "csv": out / f"{stem}.csv",
            "npz": out / f"{stem}.npz",
            "json": out / f"{stem}.json",
        }
        if self.measurements is not None:
            paths["measurements"] = out / f"{stem}_measurements.csv"
        for p in paths.values():
            check_new_file(p, "run file")
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(series)
        cols = list(series.values())
        for i in range(len(self.t)):
            w.writerow([repr(float(c[i])) for c in cols])
        atomic_write_text(paths["csv"], buf.getvalue())

        ticks = self.ticks._series() if self.ticks is not None else {}

        def write_npz(fh: Any) -> None:
            np.savez_compressed(fh, allow_pickle=False, **series, **ticks)

        atomic_write(paths["npz"], write_npz)
        if self.measurements is not None:
            from butterfly_robot.logs import write_csv_log

            write_csv_log(self.measurements, paths["measurements"])
        meta = {
            "summary": self.summary(),
            "metadata": self.metadata,
            "files": {k: v.name for k, v in paths.items() if k != "json"},
            "columns": list(series),
            **({"tick_arrays": list(ticks)} if ticks else {}),
        }
        atomic_write_json(paths["json"], meta)
        return paths

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> SimulationResult:
        """Load a result saved by :meth:`save` from its ``.json`` or ``.npz`` path."""
        p = Path(path)
        json_path = p.with_suffix(".json")
        npz_path = p.with_suffix(".npz")
        meta = json.loads(json_path.read_text(encoding="utf-8"))
        with np.load(npz_path, allow_pickle=False) as data:
            s = {k: np.array(data[k]) for k in data.files}
        summ = meta["summary"]
        ticks = None
        if "tick_t_s" in s:
            need = summ.get("friction_need_per_tick")
            ticks = TickSamples(
                t=s["tick_t_s"],
                states=np.stack(
                    [s[k] for k, _ in TICK_SERIES[1:5]],
                    axis=1,
                ).reshape(-1, 4),
                u=s["tick_u_Nm"],
                normal_force=s["tick_normal_force_N"],
                friction_force=s["tick_friction_force_N"],
                friction_need=math.inf if need is None else float(need),
            )
        events = tuple(
            Event(e["kind"], float(e["t_s"]), tuple(float(v) for v in e["state"]))
            for e in summ["events"]
        )
        return cls(
            status=summ["status"],
            message=summ["message"],
            t=s["t_s"],
            states=np.stack(
                [s["theta_rad"], s["varphi_rad"], s["theta_dot_rad_s"], s["varphi_dot_rad_s"]],
                axis=1,
            ),
            u=s["u_Nm"],
            normal_force=s["normal_force_N"],
            friction_force=s["friction_force_N"],
            energy=s["energy_J"],
            vhc_error=s["vhc_error_rad"],
            iom_error=s["integral_of_motion_error_rad2_s2"],
            events=events,
            rhs_evaluations=int(summ["rhs_evaluations"]),
            wall_time=float(summ["wall_time_s"]),
            metadata=meta["metadata"],
            ticks=ticks,
        )
