"""Replay a recorded run offline through the observer and the controller.

Each tick of the log is fed, as the robot's loop would, to the package's controller
(:class:`~butterfly_robot.deploy.runtime.PythonController`) and, if a C compiler is
found, to the exported C library: the encoder reading, and the camera frame that
arrived at that tick with its capture time (the log's ``camera_t_capture_s``, else
``t`` minus the camera latency). Both start from the designed launch state. The result
compares their torques with the logged one and keeps the estimated state, the
transverse error and the phase.
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from butterfly_robot.logs import RecordedRun

__all__ = ["TORQUE_AGREEMENT_NM", "ReplayResult", "export_mismatch", "replay"]

FloatArray = NDArray[np.float64]

#: Largest |C torque - package torque| (N m) of a replay whose two controllers agree.
#: Fed the same ticks, the exported C and the package's controller do the same
#: arithmetic: the software-in-the-loop tests find their torques equal to the bit over
#: 2 s and within 1e-12 N m over 20 s (tests/test_deploy.py), and a replay of a matching
#: export gives 0. 1e-9 N m leaves three orders of magnitude for another compiler's
#: rounding (contracted multiply-adds) and is 10^-8 of the 0.1 N m torque limit; an
#: export of another config differs by 0.1 N m and more.
TORQUE_AGREEMENT_NM = 1e-9


@dataclass(frozen=True, eq=False)
class ReplayResult:
    """The controller's answers to a recorded run, tick by tick (time-first arrays).

    Attributes
    ----------
    t : ndarray, shape (N,)
        Tick times (s).
    torque_logged : ndarray, shape (N,)
        What the robot's loop sent (N m).
    torque_python, torque_c : ndarray, shape (N,)
        What the package's controller and the exported C library send (N m);
        ``torque_c`` is None without a C compiler.
    state : ndarray, shape (N, 4)
        Estimate ``(theta, varphi, theta_dot, varphi_dot)`` (rad, rad/s).
    transverse : ndarray, shape (N, 3)
        ``(y, y_dot, I)`` at the estimate.
    phase : ndarray, shape (N,)
        ``varphi`` minus the orbit's origin, modulo its period (rad).
    status : ndarray of int, shape (N,)
        ``bfr_step`` status bits (``bfr_controller.h``).
    log : dict
        The log's summary (source, format, malformed and skipped lines).
    """

    t: FloatArray
    torque_logged: FloatArray
    torque_python: FloatArray
    torque_c: FloatArray | None
    state: FloatArray
    transverse: FloatArray
    phase: FloatArray
    status: NDArray[np.int64]
    log: dict[str, Any]
    #: What differs between the config of the replay and the one the exported C was
    #: made for (``export_mismatch``); empty when they agree or the export does not say.
    config_mismatch: tuple[str, ...] = ()

    @property
    def controllers_agree(self) -> bool:
        """The C and the package's torques agree to :data:`TORQUE_AGREEMENT_NM` (True
        without the C)."""
        if self.torque_c is None:
            return True
        return bool(np.max(np.abs(self.torque_c - self.torque_python)) <= TORQUE_AGREEMENT_NM)

    def disagreement(self) -> str | None:
        """One line saying how the two controllers disagree and why; None if they agree."""
        if self.controllers_agree or self.torque_c is None:
            return None
        diff = float(np.max(np.abs(self.torque_c - self.torque_python)))
        why = (
            "the export was made for another config: " + "; ".join(self.config_mismatch)
            if self.config_mismatch
            else "check that --exported was exported from this --config"
        )
        return (
            f"the exported C and the package's controller disagree by up to {diff:.3g} N m "
            f"(more than the {TORQUE_AGREEMENT_NM:g} N m of rounding they may differ by); "
            f"{why}"
        )

    def summary(self) -> dict[str, Any]:
        from butterfly_robot.deploy.library import FAULTS, describe_status

        seen = int(np.bitwise_or.reduce(self.status)) if len(self.status) else 0
        faulted = np.flatnonzero(self.status & FAULTS)
        out: dict[str, Any] = {
            **self.log,
            "max_abs_torque_python_minus_logged_Nm": float(
                np.max(np.abs(self.torque_python - self.torque_logged))
            ),
            "rms_torque_python_minus_logged_Nm": float(
                np.sqrt(np.mean((self.torque_python - self.torque_logged) ** 2))
            ),
            "status_seen": describe_status(seen),
            "first_fault_at_s": float(self.t[faulted[0]]) if faulted.size else None,
            "transverse_error_final": self.transverse[-1].tolist(),
        }
        if self.torque_c is not None:
            out["max_abs_torque_c_minus_logged_Nm"] = float(
                np.max(np.abs(self.torque_c - self.torque_logged))
            )
            out["max_abs_torque_c_minus_python_Nm"] = float(
                np.max(np.abs(self.torque_c - self.torque_python))
            )
            out["controllers_agree"] = self.controllers_agree
            out["config_mismatch"] = list(self.config_mismatch)
        return out

    def figure(self) -> Any:
        """Torques, estimated state, transverse error and phase against time."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(4, 1, figsize=(8, 9), sharex=True)
        ax[0].plot(self.t, self.torque_logged, label="logged", lw=1.2)
        ax[0].plot(self.t, self.torque_python, "--", label="package", lw=1)
        if self.torque_c is not None:
            ax[0].plot(self.t, self.torque_c, ":", label="exported C", lw=1)
        ax[0].set_ylabel("torque (N m)")
        ax[0].legend(loc="upper right", fontsize=8)
        ax[1].plot(self.t, self.state[:, 2], label="theta_dot")
        ax[1].plot(self.t, self.state[:, 3], label="varphi_dot")
        ax[1].set_ylabel("estimate (rad/s)")
        ax[1].legend(loc="upper right", fontsize=8)
        for j, name in enumerate(("y (rad)", "y_dot (rad/s)", "I (rad²/s²)")):
            ax[2].plot(self.t, self.transverse[:, j], label=name, lw=1)
        ax[2].set_ylabel("transverse error")
        ax[2].legend(loc="upper right", fontsize=8)
        ax[3].plot(self.t, self.phase, lw=1)
        ax[3].set_ylabel("phase (rad)")
        ax[3].set_xlabel("t (s)")
        fig.tight_layout()
        return fig

    def save(self, folder: Path) -> None:
        """Write ``replay.csv``, ``replay.json`` and ``replay.png`` into ``folder``."""
        import csv

        from butterfly_robot.io import atomic_write, atomic_write_json, atomic_write_text

        cols: dict[str, Any] = {
            "t_s": self.t,
            "torque_logged_Nm": self.torque_logged,
            "torque_python_Nm": self.torque_python,
        }
        if self.torque_c is not None:
            cols["torque_c_Nm"] = self.torque_c
        for j, n in enumerate(("theta_rad", "varphi_rad", "theta_dot_rad_s", "varphi_dot_rad_s")):
            cols[n] = self.state[:, j]
        for j, n in enumerate(("y_rad", "y_dot_rad_s", "I_rad2_s2")):
            cols[n] = self.transverse[:, j]
        cols["phase_rad"] = self.phase
        cols["status"] = self.status
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(cols)
        arrays = list(cols.values())
        for i in range(len(self.t)):
            w.writerow([repr(a[i].item()) for a in arrays])
        atomic_write_text(folder / "replay.csv", buf.getvalue())
        atomic_write_json(folder / "replay.json", self.summary())
        fig = self.figure()
        png = io.BytesIO()
        fig.savefig(png, format="png", dpi=100)
        atomic_write(folder / "replay.png", lambda fh: fh.write(png.getvalue()))


def replay(
    run: RecordedRun,
    config: Any,
    *,
    exported: Any = None,
    use_c: bool | None = None,
    camera_latency: float | None = None,
    stabilizer: Any = None,
) -> ReplayResult:
    """Feed ``run`` to the package's controller for ``config`` (and to the exported C).

    Parameters
    ----------
    run : RecordedRun
    config : butterfly_robot.config.RobotConfig
        The motion the robot ran (orbit, gains, ``[loop]`` observer settings).
    exported : path or ExportedController, optional
        An exported controller folder; default: export ``config`` into a temporary
        folder (built once, then cached).
    use_c : bool or None
        Also run the exported C; ``None``: if a C compiler is found.
    camera_latency : float, optional
        Latency (s) for frames without a capture time; default ``[loop]``
        ``camera_latency_s`` (realistic default 8 ms).
    stabilizer : butterfly_robot.control.Stabilizer, optional
        The design for ``config`` at its control rate, if already built.
    """
    import tempfile

    from butterfly_robot.compiled import compiler
    from butterfly_robot.control import stabilizer_from_config
    from butterfly_robot.deploy import ExportedController, export_settings, sources_from_config
    from butterfly_robot.deploy.runtime import PythonController
    from butterfly_robot.loop import loop_options
    from butterfly_robot.planning.reduced import on_constraint

    opts = loop_options(config.loop, realistic=True)
    latency = opts.camera_latency if camera_latency is None else float(camera_latency)
    if not (math.isfinite(latency) and latency >= 0):
        raise ValueError(f"`camera_latency` must be >= 0 s, got {camera_latency!r}")
    settings = export_settings(config)
    observer = opts.observer_settings()
    stab = stabilizer or stabilizer_from_config(config, control_rate=settings.control_rate)
    x0 = on_constraint(stab.reduced, config.launch.varphi, config.launch.varphi_dot)
    routes: list[Any] = [PythonController(stab, observer, settings, x0)]
    want_c = (compiler() is not None) if use_c is None else use_c
    tmp = None
    if want_c:
        if isinstance(exported, ExportedController):
            routes.append(exported)
        elif exported is not None:
            routes.append(ExportedController(exported))
        else:
            tmp = tempfile.TemporaryDirectory()
            folder = Path(tmp.name)
            sources_from_config(config, settings, stabilizer=stab).write(folder)
            routes.append(ExportedController(folder))
    q = 2 * math.pi / observer.encoder_counts
    counts = run.encoder_counts if run.encoder_counts is not None else run.theta / q
    n = len(run.t)
    torques = np.zeros((len(routes), n))
    state = np.zeros((n, 4))
    transverse = np.zeros((n, 3))
    phase = np.zeros(n)
    status = np.zeros(n, dtype=np.int64)
    for r in routes:
        r.init(None)
    try:
        for i in range(n):
            t = float(run.t[i])
            cam = None
            if math.isfinite(run.camera_x[i]) and math.isfinite(run.camera_y[i]):
                tc = run.camera_t_capture[i]
                tc = float(tc) if math.isfinite(tc) else t - latency
                cam = (tc, float(run.camera_x[i]), float(run.camera_y[i]))
            for j, r in enumerate(routes):
                torques[j, i] = r.step_torque(t, float(counts[i]), cam)
            last = routes[-1].last
            state[i] = last.state
            transverse[i] = last.transverse
            phase[i] = last.phase
            status[i] = last.status
    finally:
        if tmp is not None:
            tmp.cleanup()
    mismatch: tuple[str, ...] = ()
    if len(routes) > 1:
        mismatch = export_mismatch(routes[1].description, config, settings, observer)
    return ReplayResult(
        config_mismatch=mismatch,
        t=run.t.copy(),
        torque_logged=run.torque.copy(),
        torque_python=torques[0],
        torque_c=torques[1] if len(routes) > 1 else None,
        state=state,
        transverse=transverse,
        phase=phase,
        status=status,
        log=run.summary(),
    )


def _flat(tables: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in tables.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def export_mismatch(
    description: dict[str, Any], config: Any, settings: Any, observer: Any
) -> tuple[str, ...]:
    """What differs between ``config`` (with its export ``settings`` and ``observer``)
    and the config an export was made for (its ``export.json`` ``description``): one
    ``"key: export X, config Y"`` per difference, config keys as in TOML.

    The export's config is its ``config_tables``, else its ``config`` text read as TOML
    (an empty text is the defaults); an export that records neither gives ``()``.
    """
    import tomllib
    from dataclasses import asdict

    from butterfly_robot.config import RobotConfig

    tables = description.get("config_tables")
    if tables is None and isinstance(description.get("config"), str):
        try:
            tables = RobotConfig.from_dict(tomllib.loads(description["config"])).to_dict()
        except (ValueError, tomllib.TOMLDecodeError):
            tables = None
    theirs: dict[str, Any] = {}
    if isinstance(tables, dict):
        theirs.update(_flat(tables))
    ours = _flat(config.to_dict()) if theirs else {}
    for name, mine, recorded in (
        ("settings", asdict(settings), description.get("settings")),
        ("observer", asdict(observer), description.get("observer")),
    ):
        if isinstance(recorded, dict):
            ours.update(_flat(mine, f"{name}."))
            theirs.update(_flat(recorded, f"{name}."))
    out = []
    for key in sorted(set(ours) | set(theirs)):
        a, b = theirs.get(key), ours.get(key)
        if a != b:
            out.append(f"{key}: export {a!r}, config {b!r}")
    return tuple(out)
