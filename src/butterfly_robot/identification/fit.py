"""Least squares on both rows of the equations of motion, from recorded runs.

Pipeline, per log (``docs/identification.md``):

1. ``theta`` (encoder) and the torque on a uniform tick grid; the torque applied over a
   tick is held (zero-order hold), so its value at a tick is the mean of the two
   neighbouring commands.
2. ``varphi`` from the camera: each frame's world position rotated into the frame with
   ``theta`` at its capture time (arrival minus the camera latency), interpolated onto
   the tick grid. A position at the axle (``x = y = 0``: what a loop prints when it sees
   no ball) is no frame; a log without frames is a frame-only run.
3. Velocities by Savitzky-Golay filters (SciPy's ``savgol_filter``, cubic, zero phase).
4. The equations integrated against a modulating function ``psi = sin^2(pi tau / T)``
   on intervals of ``T = interval_s`` (half overlapping): no acceleration is needed.
5. Intervals dropped per row, each with its reason: the filter's edges and camera gaps
   (both rows), a frame slower than ``min_speed`` (the frame row only: the sign of the
   Coulomb friction is undefined there; the ball row does not contain it), and outliers
   of a first fit, per log against that log's own spread.
6. In stages. (a) With frame-only runs: the friction (and ``J_f``) from their frame
   rows. (b) The ball row is homogeneous in ``(m, J_b)`` (``m Y_m + J_b Y_J = 0``): it
   is fitted for the ratio ``k = J_b / (m r^2)`` alone, ``Y_m + k r^2 Y_J = 0``, which
   no common scale of ``(m, J_b)`` can make smaller. (c) The frame row, against the
   torque, gives the scale: ``J_f``, ``m`` (with ``J_b = k m r^2``) and the friction
   not found in (a). If the frame row cannot determine ``m`` (a slowly rolling robot,
   where ``m`` and ``J_f`` move together), ``m`` is kept at the config and (c) is
   solved again with it. Each log's rows are weighted by the inverse spread of their
   own residual, per row; the ball row's residual does not depend on the scale.
7. The camera latency by a scan of the fit's cost, refined by a parabola.
8. Standard errors: the larger of a moving-block bootstrap (blocks of ``block_s``) of
   the whole staged fit and the linearized least-squares error, combined with the
   change of the estimate when the intervals are :data:`CONSISTENCY_FACTOR` times
   longer (a right model gives the same numbers up to noise: this part measures the
   model's bias, which the noise-only errors do not see).
9. A parameter counts as identified only if its relative standard error is below
   :data:`REL_SE_BOUND`, its value is physical (:func:`_physical`), and the fit does not
   lower the correlation of a row it comes from with the data (by more than
   :data:`CORRELATION_TOL`). Otherwise it is reported with the reason, kept at the
   config, and :meth:`IdentificationResult.config` does not write it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from butterfly_robot.identification.regressor import momentum_regressor
from butterfly_robot.logs import LogError, RecordedRun

__all__ = [
    "CORRELATION_TOL",
    "INTERVAL_SIGMAS",
    "LATENCY_SE_BOUND",
    "PARAMETERS",
    "REL_SE_BOUND",
    "Estimate",
    "IdentificationResult",
    "IdentifySettings",
    "identify",
]

FloatArray = NDArray[np.float64]

#: Identifiable parameters: name -> unit.
PARAMETERS = {
    "frame_inertia": "kg m^2",
    "ball_mass": "kg",
    "ball_inertia": "kg m^2",
    "coulomb_forward": "N m",
    "coulomb_backward": "N m",
    "viscous": "N m s",
    "camera_latency": "s",
}
_LS = (
    "frame_inertia",
    "ball_mass",
    "ball_inertia",
    "coulomb_forward",
    "coulomb_backward",
    "viscous",
)
#: Relative singular value below which a direction of the parameters is not seen.
RANK_TOL = 1e-6
#: A parameter is identified only if its relative standard error (the larger of the
#: bootstrap's and the linearized one) is below this.
REL_SE_BOUND = 0.10
#: The camera latency may be 0: its bound is absolute (s), not relative.
LATENCY_SE_BOUND = 0.002
#: The fit may not lower a row's correlation with the data by more than this.
CORRELATION_TOL = 0.002
#: The reported interval is the estimate +- this many standard errors. Three, not two:
#: in closed loop the camera's noise reaches the torque through the controller, a bias
#: no error above sees (the ball mass 2.7 standard errors high on the synthetic truth
#: of docs/identification.md).
INTERVAL_SIGMAS = 3.0
#: The consistency check fits again on intervals this many times longer (step 8).
CONSISTENCY_FACTOR = 2.0
#: A camera position closer than this to the axle (m) is no ball seen (a loop prints
#: ``x = y = 0`` then); the ball centre is never near the axle.
NO_BALL_RADIUS_M = 1e-3


@dataclass(frozen=True)
class IdentifySettings:
    """How the logs are smoothed, which samples are used, how the latency is scanned.

    Parameters
    ----------
    window_s : float
        Width of the Savitzky-Golay filter that gives the encoder's velocity (s).
    polyorder : int
        Its polynomial order.
    interval_s : float
        Length of the intervals over which the equations are integrated (s).
    camera_window_s : float
        Width of the filter of the camera's ``varphi`` (s).
    min_speed : float
        Frame rows of intervals with ``|theta_dot|`` below it (rad/s) somewhere are
        dropped (the Coulomb friction's sign is undefined there); ball rows are kept.
    gap_s : float
        A grid point farther than this (s) from a camera frame is in a gap (dropped).
    outlier_sigma : float
        Residuals beyond this many robust standard deviations of their own log and row
        are outliers (dropped).
    latency_range : tuple of float
        Scanned camera latencies (s): ``(lo, hi, step)``.
    bootstrap : int
        Bootstrap resamples for the standard errors.
    block_s : float
        Block length of the moving-block bootstrap (s).
    seed : int
        Seed of the bootstrap.
    allow_negative_viscous : bool
        Accept a negative viscous friction as identified (it is not physical for an
        axle; default False).
    """

    window_s: float = 0.041
    polyorder: int = 3
    interval_s: float = 0.3
    camera_window_s: float = 0.1
    min_speed: float = 0.1
    gap_s: float = 0.05
    outlier_sigma: float = 6.0
    latency_range: tuple[float, float, float] = (0.0, 0.03, 0.002)
    bootstrap: int = 200
    block_s: float = 0.5
    seed: int = 0
    allow_negative_viscous: bool = False

    def __post_init__(self) -> None:
        for key in (
            "window_s",
            "interval_s",
            "camera_window_s",
            "min_speed",
            "gap_s",
            "outlier_sigma",
            "block_s",
        ):
            v = getattr(self, key)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"`{key}` must be a positive number, got {v!r}")
        lo, hi, step = self.latency_range
        if not (0 <= lo <= hi and step > 0):
            raise ValueError(
                f"`latency_range` must be (lo, hi, step) with 0 <= lo <= hi, "
                f"step > 0, got {self.latency_range!r}"
            )
        if self.bootstrap < 0:
            raise ValueError(f"`bootstrap` must be >= 0, got {self.bootstrap!r}")


@dataclass(frozen=True)
class Estimate:
    """One parameter: the fit's estimate, its standard error, and whether it counts.

    Attributes
    ----------
    value : float
        What the result uses: the estimate if identified, else the config's value.
    estimate : float or None
        The fit's number (``None``: the data gave none).
    stderr : float or None
        Its standard error (the larger of the bootstrap's and the linearized one).
    identified : bool
        Whether the estimate counts (the rules of the module's docstring).
    reason : str
        Why not, if not ("" if identified).
    note : str
        How the estimate was obtained (its stage, where its scale comes from).
    """

    name: str
    unit: str
    value: float
    estimate: float | None
    stderr: float | None
    config_value: float
    free: bool
    identified: bool
    reason: str = ""
    note: str = ""

    @property
    def interval(self) -> tuple[float, float] | None:
        """``estimate +- INTERVAL_SIGMAS stderr``, or None."""
        if self.estimate is None or self.stderr is None or not math.isfinite(self.stderr):
            return None
        h = INTERVAL_SIGMAS * self.stderr
        return (self.estimate - h, self.estimate + h)

    @property
    def rel_stderr(self) -> float | None:
        if self.estimate is None or self.stderr is None or self.estimate == 0:
            return None
        return abs(self.stderr / self.estimate)

    def to_dict(self) -> dict[str, Any]:
        return {
            "value": self.value,
            "estimate": self.estimate,
            "stderr": self.stderr,
            "rel_stderr": self.rel_stderr,
            "interval": list(self.interval) if self.interval else None,
            "unit": self.unit,
            "config_value": self.config_value,
            "free": self.free,
            "identified": self.identified,
            "reason": self.reason,
            **({"note": self.note} if self.note else {}),
        }


@dataclass(frozen=True, eq=False)
class IdentificationResult:
    """Estimates, fit quality before (config values) and after, and what was dropped.

    Attributes
    ----------
    estimates : dict of Estimate
        By name (:data:`PARAMETERS`).
    ratio : Estimate or None
        ``J_b / (m r^2)`` (``r``: rolling radius), what the ball row sees.
    scale : str
        Where the scale of ``(m, J_b)`` comes from (the frame row, or the config).
    residual_rms : dict
        ``{"before": (frame, ball), "after": (frame, ball)}``: the frame row's in N m s,
        the ball row's divided by ``m`` (scale-free).
    correlation : dict
        Correlation of measured and predicted, per row, before and after.
    dropped : dict
        Intervals dropped, by row and reason.
    used : dict
        Intervals used, per row.
    logs : list of dict
        Per log: its summary, kind, rows used, dropped, weights and share of each row.
    latency_scan : tuple of ndarray
        Scanned latencies (s) and the fit's cost at each.
    series : dict of ndarray
        For the figure: time, measured and predicted of both rows (after).
    """

    estimates: dict[str, Estimate]
    ratio: Estimate | None
    scale: str
    residual_rms: dict[str, tuple[float, float]]
    correlation: dict[str, tuple[float, float]]
    dropped: dict[str, dict[str, int]]
    used: dict[str, int]
    latency_scan: tuple[FloatArray, FloatArray] | None
    logs: list[dict[str, Any]]
    series: dict[str, FloatArray] = field(default_factory=dict)

    @property
    def ball_inertia_ratio(self) -> float | None:
        """The ratio's estimate, if the ball rows gave one."""
        return None if self.ratio is None else self.ratio.estimate

    def summary(self) -> dict[str, Any]:
        return {
            "estimates": {k: e.to_dict() for k, e in self.estimates.items()},
            "ball_inertia_ratio_Jb_over_m_r2": None if self.ratio is None else self.ratio.to_dict(),
            "scale_of_ball_mass_and_inertia": self.scale,
            "rules": {
                "rel_stderr_bound": REL_SE_BOUND,
                "latency_stderr_bound_s": LATENCY_SE_BOUND,
                "correlation_tol": CORRELATION_TOL,
                "interval_sigmas": INTERVAL_SIGMAS,
            },
            "residual_rms": {k: list(v) for k, v in self.residual_rms.items()},
            "correlation": {k: list(v) for k, v in self.correlation.items()},
            "intervals_used": self.used,
            "intervals_dropped": self.dropped,
            "logs": self.logs,
        }

    def config(self, base: Any) -> Any:
        """``base`` (a RobotConfig) with the identified values only: ``[ball]``,
        ``[frame]`` inertia, and the ``[loop]`` friction and camera latency. Parameters
        that are not identified keep ``base``'s values."""
        from butterfly_robot.config import ConfigError, RobotConfig

        doc = base.to_dict()

        def val(name: str) -> float | None:
            est = self.estimates[name]
            return est.value if est.free and est.identified else None

        if (v := val("viscous")) is not None and v < 0:
            raise ValueError(
                f"the identified viscous friction is {v:.4g} N m s, negative (accepted by "
                "allow_negative_viscous); the realistic loop takes only values >= 0 "
                "([loop] viscous_friction_Nms): leave viscous out of --free to export"
            )
        if (v := val("ball_mass")) is not None:
            doc["ball"]["mass"] = v
        if (v := val("ball_inertia")) is not None:
            doc["ball"]["inertia"] = v
        if (v := val("frame_inertia")) is not None:
            doc["frame"]["inertia"] = v
        loop = dict(doc.get("loop", {}))
        for name, key in (
            ("coulomb_forward", "coulomb_friction_Nm"),
            ("coulomb_backward", "coulomb_friction_backward_Nm"),
            ("viscous", "viscous_friction_Nms"),
            ("camera_latency", "camera_latency_s"),
        ):
            if (v := val(name)) is not None:
                loop[key] = v
        if loop:
            doc["loop"] = loop
        try:
            return RobotConfig.from_dict(doc)
        except ConfigError as exc:
            raise ConfigError(
                f"the identified values do not make a valid config: {exc}; the identified "
                "parameters are each physical, but not together with the config's others "
                "(for example a lighter ball with the config's inertia): add the other one "
                "to --free, or fix this one"
            ) from exc

    def figure(self) -> Any:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        s = self.series
        fig, ax = plt.subplots(2, 1, figsize=(8, 6))
        for a, row, title in (
            (ax[0], "frame", "frame row (N m s)"),
            (ax[1], "ball", "ball row / m (m^2 / s)"),
        ):
            a.plot(s[f"{row}_t"], s[f"{row}_measured"], ".", ms=2, label="measured")
            a.plot(s[f"{row}_t"], s[f"{row}_predicted"], ".", ms=2, label="predicted (identified)")
            a.set_ylabel(title)
            a.legend(loc="upper right", fontsize=8)
        ax[0].set_title("each point: the row integrated against psi over one interval")
        ax[1].set_xlabel("interval time (s, logs one after another)")
        fig.tight_layout()
        return fig


@dataclass
class _Prepared:
    t: FloatArray
    xi: FloatArray
    u: FloatArray
    keep_frame: NDArray[np.bool_]  # samples the frame row may use
    keep_ball: NDArray[np.bool_]  # samples the ball row may use
    ball: bool  # False: a frame-only run (no camera frames)
    still: bool  # the frame (nearly) still throughout: a ball-on-a-still-frame run
    dropped: dict[str, int]  # samples, by reason


def _window(width_s: float, dt: float, s: IdentifySettings) -> int:
    n = max(s.polyorder + 2, round(width_s / dt))
    return n + 1 - n % 2


def _savgol(
    y: FloatArray, dt: float, width_s: float, s: IdentifySettings
) -> tuple[FloatArray, ...]:
    from scipy.signal import savgol_filter

    n = _window(width_s, dt, s)
    return tuple(savgol_filter(y, n, s.polyorder, deriv=d, delta=dt, mode="interp") for d in (0, 1))


def min_samples(dt: float, s: IdentifySettings, factor: float = CONSISTENCY_FACTOR) -> int:
    """The fewest ticks a log needs (at tick ``dt``): the filters' edges on both ends and
    one whole integration interval between them, of the consistency check's length
    (``factor`` times ``interval_s``)."""
    half = _window(s.window_s, dt, s) // 2 + 1
    width = max(4, round(factor * s.interval_s / dt))
    return max(2 * half + width + 2, _window(s.camera_window_s, dt, s) + 1)


def _prepare(
    run: RecordedRun, robot: Any, latency: float, s: IdentifySettings, factor: float
) -> _Prepared:
    t = run.t
    where = run.source or "a log"
    if len(t) < 2:
        raise LogError(f"{where}: {len(t)} sample(s); identify needs a recorded run")
    dt = float(np.median(np.diff(t)))
    need = min_samples(dt, s, factor)
    grid = np.arange(t[0], t[-1] + 0.5 * dt, dt)
    if len(grid) < need:
        raise LogError(
            f"{where}: {len(t)} samples ({t[-1] - t[0]:.3g} s); identify needs at least {need} "
            f"samples ({need * dt:.3g} s at this log's {dt * 1e3:.3g} ms tick): the velocity "
            f"filters' edges and one integration interval of {factor * s.interval_s:g} s (the "
            "consistency check's); record longer"
        )
    theta = np.interp(grid, t, run.theta)
    # Zero-order hold: the torque u_k acts over [t_k, t_k+1). The integrals are sums over
    # the grid points (trapezoids), so the value at a point is the mean of the two holds
    # that meet there: then each hold is weighted by psi at its middle, as it acts. (The
    # held value itself would shift the torque by half a tick, which moves the ball mass
    # by about 2 % on the synthetic truth of docs/identification.md.)
    held = run.torque[np.clip(np.searchsorted(t, grid, side="right") - 1, 0, len(t) - 1)]
    u = held.copy()
    u[1:] = 0.5 * (held[1:] + held[:-1])
    th, th_d = _savgol(theta, dt, s.window_s, s)
    x_all, y_all = run.camera_x, run.camera_y
    cam = np.isfinite(x_all) & np.isfinite(y_all)
    cam &= np.hypot(np.where(cam, x_all, 0.0), np.where(cam, y_all, 0.0)) >= NO_BALL_RADIUS_M
    half = _window(s.window_s, dt, s) // 2 + 1
    edge = np.zeros(len(grid), dtype=bool)
    edge[:half] = edge[-half:] = True
    gap = np.zeros(len(grid), dtype=bool)
    ball = bool(np.any(cam))
    if not ball:
        # A frame-only run (the ball taken out): the frame row with J_f and friction only.
        xi = np.stack([th, np.full(len(grid), math.nan), th_d, np.zeros(len(grid))], axis=1)
    else:
        if np.count_nonzero(cam) < 10:
            raise LogError(
                f"{where}: {np.count_nonzero(cam)} camera frames; the ball row and the "
                "camera latency need the ball's position (at least 10 frames; a frame-only "
                "run has none)"
            )
        tc = run.t[cam] - latency
        th_c = np.interp(tc, grid, th)
        x, y = x_all[cam], y_all[cam]
        c, sn = np.cos(th_c), np.sin(th_c)
        varphi_c = np.unwrap(np.arctan2(c * x + sn * y, -sn * x + c * y))
        order = np.argsort(tc, kind="stable")
        tc, varphi_c = tc[order], varphi_c[order]
        keep_frames = np.concatenate([[True], np.diff(tc) > 0])
        tc, varphi_c = tc[keep_frames], varphi_c[keep_frames]
        varphi = np.interp(grid, tc, varphi_c)
        vp, vp_d = _savgol(varphi, dt, s.camera_window_s, s)
        edge |= (grid < tc[0] + s.window_s) | (grid > tc[-1] - s.window_s)
        idx = np.searchsorted(tc, grid)
        left = np.abs(grid - tc[np.clip(idx - 1, 0, len(tc) - 1)])
        right = np.abs(tc[np.clip(idx, 0, len(tc) - 1)] - grid)
        gap = np.minimum(left, right) > s.gap_s
        phi = robot.dynamics.geometry.phi_from_varphi(vp)
        xi = np.stack([th, phi, th_d, vp_d], axis=1)
    slow = np.abs(th_d) < s.min_speed
    both = ~(edge | gap)
    dropped = {
        "edge": int(np.count_nonzero(edge)),
        "camera_gap": int(np.count_nonzero(gap & ~edge)),
        "slow_frame": int(np.count_nonzero(slow & both)),
    }
    still = bool(np.mean(slow[both]) > 0.9) if np.any(both) else False
    return _Prepared(
        grid, xi, u, both & ~slow, both & ball, ball=ball, still=still, dropped=dropped
    )


def _columns(prep: _Prepared, f_mom: Any, s: IdentifySettings) -> tuple[Any, ...]:
    """Rows of the equations integrated over intervals of ``interval_s`` (half
    overlapping): frame row (k, 6), ball row (k, 6), integrated torque (k,), the
    intervals' mid times, which intervals each row may use (no dropped sample), and the
    momentum part of the ball row (k, 3)."""
    n = len(prep.t)
    dt = float(prep.t[1] - prep.t[0])
    if prep.ball:
        ypi, yf = f_mom.map(n)(prep.xi.T)
        ypi = np.asarray(ypi).reshape(2, n, 3).transpose(1, 0, 2)  # (n, 2, 3)
        yf = np.asarray(yf).reshape(2, n, 3).transpose(1, 0, 2)
    else:
        # No ball: the momentum is J_f theta_dot, and no force but the torque.
        ypi = np.zeros((n, 2, 3))
        ypi[:, 0, 0] = prep.xi[:, 2]
        yf = np.zeros((n, 2, 3))
    thd = prep.xi[:, 2]
    sig = np.stack([(thd > 0).astype(float), -(thd < 0).astype(float), thd], axis=1)
    width = max(4, round(s.interval_s / dt))
    starts = np.arange(0, n - width, max(1, width // 2))
    ends = starts + width
    # Modulating function psi = sin^2(pi tau / T) on each interval: integrating by parts,
    # int psi (d pi/dt - f - tau) dt = -int psi' pi dt - int psi f dt - int psi tau dt = 0,
    # so the momentum enters averaged over the interval, not sampled at its ends.
    tau = np.arange(width + 1) * dt
    big_t = width * dt
    psi = np.sin(np.pi * tau / big_t) ** 2
    dpsi = (np.pi / big_t) * np.sin(2 * np.pi * tau / big_t)
    quad = np.full(width + 1, dt)
    quad[0] = quad[-1] = dt / 2  # trapezoid weights

    def wint(y: FloatArray, kern: FloatArray) -> FloatArray:
        """int kern(tau) y(t_start + tau) dtau for every interval, any trailing shape."""
        flat = y.reshape(n, -1)
        win = np.lib.stride_tricks.sliding_window_view(flat, width + 1, axis=0)[starts]
        return (win @ (kern * quad)).reshape(len(starts), *y.shape[1:])

    a = -wint(ypi, dpsi) - wint(yf, psi)  # (k, 2, 3)
    fr = wint(sig, psi)
    a1 = np.column_stack([a[:, 0, :], fr])
    a2 = np.column_stack([a[:, 1, :], np.zeros((len(starts), 3))])
    torque = wint(prep.u, psi)
    mom2 = -wint(ypi, dpsi)[:, 1, :]

    def whole(keep: NDArray[np.bool_]) -> NDArray[np.bool_]:
        bad = np.concatenate([[0], np.cumsum(~keep)])
        return np.asarray((bad[ends + 1] - bad[starts]) == 0)

    mid = 0.5 * (prep.t[starts] + prep.t[ends])
    return a1, a2, torque, mid, whole(prep.keep_frame), whole(prep.keep_ball), mom2


@dataclass
class _Design:
    a1: FloatArray  # frame row (k, 6)
    a2: FloatArray  # ball row (k, 6)
    u: FloatArray  # integrated torque (k,)
    t: FloatArray
    block: NDArray[np.int64]
    log: NDArray[np.int64]  # which log each interval comes from
    mom2: FloatArray  # the momentum part of the ball row (k, 3)
    ok1: NDArray[np.bool_]  # the frame row of this interval is used
    ok2: NDArray[np.bool_]  # the ball row of this interval is used

    def take(self, idx: NDArray[Any]) -> _Design:
        return _Design(*(getattr(self, f)[idx] for f in _DESIGN_FIELDS))


_DESIGN_FIELDS = ("a1", "a2", "u", "t", "block", "log", "mom2", "ok1", "ok2")


def _build(
    runs: Sequence[RecordedRun],
    robot: Any,
    latency: float,
    s: IdentifySettings,
    f_reg: Any,
    factor: float = CONSISTENCY_FACTOR,
) -> tuple[_Design, list[dict[str, Any]]]:
    parts: list[tuple[Any, ...]] = []
    info: list[dict[str, Any]] = []
    t_off = 0.0
    block0 = 0
    for j, run in enumerate(runs):
        prep = _prepare(run, robot, latency, s, factor)
        a1, a2, u, mid, w1, w2, mom2 = _columns(prep, f_reg, s)
        k = w1 | w2
        tt = mid[k] - prep.t[0]
        blocks = block0 + np.floor(tt / s.block_s).astype(np.int64)
        block0 = int(blocks.max()) + 1 if blocks.size else block0
        n = int(np.count_nonzero(k))
        parts.append(
            (
                a1[k],
                a2[k],
                u[k],
                tt + t_off,
                blocks,
                np.full(n, j, dtype=np.int64),
                mom2[k],
                w1[k],
                w2[k],
            )
        )
        kind = (
            "frame-only"
            if not prep.ball
            else ("ball on a still frame" if prep.still else "ball rolling")
        )
        info.append(
            {
                "kind": kind,
                "ball": prep.ball,
                "intervals": len(mid),
                "samples_dropped": prep.dropped,
            }
        )
        t_off += float(prep.t[-1] - prep.t[0])
    d = _Design(*(np.concatenate([p[i] for p in parts]) for i in range(9)))
    return d, info


@dataclass(frozen=True)
class _Plan:
    """What each stage fits (columns of ``_LS``)."""

    stage_a: tuple[int, ...]  # on the frame rows of the frame-only runs, first
    ratio: bool  # k = J_b / (m r^2) from the ball rows
    frame: tuple[int, ...]  # on all frame rows (1 = m, with J_b = k m r^2 if jb_ratio)
    jb_ratio: bool  # J_b = k m r^2
    m_ratio: bool  # m = J_b / (k r^2), J_b at the config
    frame_only: tuple[bool, ...]  # per log


@dataclass
class _Fit:
    p: FloatArray
    k: float | None
    lin: FloatArray  # linearized standard errors (nan: not estimated)
    k_lin: float
    r1: FloatArray  # frame residual per interval (nan where the row is not used)
    e2: FloatArray  # ball residual / m per interval (nan where not used)


def _lsq(a: FloatArray, b: FloatArray, wt: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Weighted least squares with scaled columns: the solution and its linearized
    standard errors."""
    aw = a * wt[:, None]
    bw = b * wt
    scale = np.linalg.norm(aw, axis=0)
    scale[scale == 0] = 1.0
    an = aw / scale
    x, *_ = np.linalg.lstsq(an, bw, rcond=None)
    res = bw - an @ x
    dof = max(len(bw) - len(x), 1)
    cov = float(res @ res) / dof * np.linalg.pinv(an.T @ an)
    return x / scale, np.sqrt(np.abs(np.diag(cov))) / scale


def _fit(
    d: _Design,
    plan: _Plan,
    p_cfg: FloatArray,
    w: tuple[FloatArray, FloatArray],
    r: float,
    sel: NDArray[np.int64] | None = None,
) -> _Fit:
    """The staged fit of the module docstring on the design's rows (``sel``: a resample)."""
    idx = np.arange(len(d.u)) if sel is None else sel
    a1, a2, u, lg = d.a1[idx], d.a2[idx], d.u[idx], d.log[idx]
    ok1, ok2 = d.ok1[idx], d.ok2[idx]
    w1, w2 = w[0][lg], w[1][lg]
    p = p_cfg.copy()
    lin = np.full(6, math.nan)
    fo = np.array(plan.frame_only)[lg]
    if plan.stage_a:
        rows = ok1 & fo
        cols = list(plan.stage_a)
        fixed = [j for j in range(6) if j not in cols]
        x, se = _lsq(a1[rows][:, cols], u[rows] - a1[rows][:, fixed] @ p[fixed], w1[rows])
        p[cols], lin[cols] = x, se
    k, k_lin = None, math.nan
    if plan.ratio:
        ym, yj = a2[ok2, 1], r**2 * a2[ok2, 2]
        ww = w2[ok2] ** 2
        den = float(np.sum(ww * yj * yj))
        if den > 0:
            k = -float(np.sum(ww * ym * yj)) / den
            e = ym + k * yj
            k_lin = math.sqrt(float(np.sum(ww * e * e)) / max(len(e) - 1, 1) / den)
        else:  # a resample without ball rows
            k = math.nan
        if plan.m_ratio:
            p[1] = p[2] / (k * r**2)
            lin[1] = abs(p[1]) * k_lin / abs(k)
        elif plan.jb_ratio and 1 not in plan.frame:
            p[2] = k * p[1] * r**2
            lin[2] = abs(p[2]) * k_lin / abs(k)
    if plan.frame:
        cols = list(plan.frame)
        a = a1[ok1].copy()
        derived_jb = plan.jb_ratio and 1 in cols and k is not None
        if derived_jb:
            assert k is not None
            a[:, 1] = a[:, 1] + k * r**2 * a[:, 2]
        known = [j for j in range(6) if j not in cols and not (derived_jb and j == 2)]
        x, se = _lsq(a[:, cols], u[ok1] - a[:, known] @ p[known], w1[ok1])
        p[cols], lin[cols] = x, se
        if derived_jb:
            assert k is not None
            p[2] = k * p[1] * r**2
            lin[2] = abs(p[2]) * math.hypot(k_lin / abs(k), se[cols.index(1)] / abs(p[1]))
    r1 = np.full(len(idx), math.nan)
    r1[ok1] = a1[ok1] @ p - u[ok1]
    e2 = np.full(len(idx), math.nan)
    kk = k if k is not None else (p[2] / (p[1] * r**2) if p[1] else 0.0)
    e2[ok2] = a2[ok2, 1] + kk * r**2 * a2[ok2, 2]
    return _Fit(p, k, lin, k_lin, r1, e2)


def _weights(
    d: _Design, fit: _Fit, n_logs: int, prev: tuple[FloatArray, FloatArray] | None
) -> tuple[FloatArray, FloatArray]:
    """Per log and row: the inverse spread of that log's own residual (the ball row's
    residual is scale-free, so no common shrinking of ``(m, J_b)`` can raise its weight);
    at the start (``prev`` None), the inverse spread of the log's data instead."""
    w1, w2 = np.ones(n_logs), np.ones(n_logs)
    for j in range(n_logs):
        m1 = (d.log == j) & d.ok1
        m2 = (d.log == j) & d.ok2
        if prev is None:
            s1 = float(np.sqrt(np.mean(d.u[m1] ** 2))) if np.any(m1) else 0.0
            s2 = float(np.sqrt(np.mean(d.a2[m2, 1] ** 2))) if np.any(m2) else 0.0
        else:
            s1 = float(np.std(fit.r1[m1])) if np.count_nonzero(m1) > 1 else 0.0
            s2 = float(np.std(fit.e2[m2])) if np.count_nonzero(m2) > 1 else 0.0
        w1[j] = 1.0 / s1 if s1 > 0 else (prev[0][j] if prev is not None else 1.0)
        w2[j] = 1.0 / s2 if s2 > 0 else (prev[1][j] if prev is not None else 1.0)
    return w1, w2


def _outliers(
    d: _Design, fit: _Fit, n_logs: int, sigma: float
) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """Rows beyond ``sigma`` robust standard deviations of their own log's residuals."""
    o1 = np.zeros(len(d.u), dtype=bool)
    o2 = np.zeros(len(d.u), dtype=bool)
    for j in range(n_logs):
        for res, ok, out in ((fit.r1, d.ok1, o1), (fit.e2, d.ok2, o2)):
            m = (d.log == j) & ok
            if np.count_nonzero(m) < 5:
                continue
            r = res[m]
            med = np.median(r)
            mad = 1.4826 * float(np.median(np.abs(r - med)))
            if mad > 0:
                out[m] = np.abs(r - med) > sigma * mad
    return o1, o2


def _unseen(
    d: _Design, cols: Sequence[int], rows: NDArray[np.bool_], w: FloatArray, a: FloatArray
) -> list[int]:
    """Columns ``cols`` of ``a`` (on ``rows``) the data cannot see: zero, or in a
    direction of a relative singular value below RANK_TOL."""
    if not cols or not np.any(rows):
        return list(cols)
    m = a[rows][:, list(cols)] * w[d.log[rows]][:, None]
    norms = np.linalg.norm(m, axis=0)
    zero = [cols[j] for j in range(len(cols)) if norms[j] == 0]
    nz = [j for j in range(len(cols)) if norms[j] > 0]
    if not nz:
        return zero
    _, sv, vt = np.linalg.svd(m[:, nz] / norms[nz], full_matrices=False)
    weak = []
    for kk in np.flatnonzero(sv < RANK_TOL * sv[0]):
        weak += [cols[nz[j]] for j in np.flatnonzero(np.abs(vt[kk]) > 0.3)]
    return sorted(set(zero + weak))


def _physical(j: int, v: float, p: FloatArray, config: Any, s: IdentifySettings) -> str:
    """Why the value ``v`` of column ``j`` is not physical ("" if it is)."""
    from butterfly_robot.model.parameters import INERTIA_SLACK, thin_shell_inertia

    name = _LS[j]
    if j in (0, 1, 2) and not v > 0:
        return f"not physical: {name} = {v:.4g} {PARAMETERS[name]}, not positive"
    if j == 2:
        bound = thin_shell_inertia(p[1], config.params.ball.radius)
        if v > bound * (1 + INERTIA_SLACK):
            return (
                f"not physical: {v:.4g} kg m^2 is above 2/3 m R_b^2 = {bound:.4g} kg m^2 "
                f"(a thin shell, +{INERTIA_SLACK:.0%}), the most a ball of mass {p[1]:.4g} kg "
                "can have"
            )
    if j in (3, 4) and v < 0:
        return f"not physical: {name} = {v:.4g} N m, negative"
    if j == 5 and v < 0 and not s.allow_negative_viscous:
        return (
            f"not physical: viscous = {v:.4g} N m s, negative (allow_negative_viscous accepts it)"
        )
    return ""


def _corr(a: FloatArray, b: FloatArray) -> float:
    if len(a) < 2 or not (np.std(a) > 0 and np.std(b) > 0):
        return math.nan
    return float(np.corrcoef(a, b)[0, 1])


def identify(
    runs: Sequence[RecordedRun],
    config: Any,
    *,
    free: Sequence[str] | None = None,
    rows: Sequence[str] = ("frame", "ball"),
    settings: IdentifySettings | None = None,
    progress: Callable[[str], None] | None = None,
) -> IdentificationResult:
    """Identify the robot's parameters from recorded runs.

    Parameters
    ----------
    runs : sequence of RecordedRun
        One or more logs of any kind: rolling runs (closed loop), frame-only runs (no
        camera frames, or ``x = y = 0``: the ball out), the ball on a still frame.
    config : RobotConfig
        Values of the parameters that are not free or not identified, and the start of
        the latency scan; the geometry (frame contour, ball radius) is taken as known.
    free : sequence of str
        Names from :data:`PARAMETERS` to estimate (default: all).
    rows : sequence of str
        ``"frame"`` (the actuated row, against the torque) and/or ``"ball"`` (the
        unactuated row).
    settings : IdentifySettings
        Smoothing, dropping, the latency scan and the bootstrap.

    Raises
    ------
    LogError
        A log too short for the filters and one integration interval, with too few
        camera frames, or logs that leave no usable interval.
    """
    from butterfly_robot.loop import loop_options
    from butterfly_robot.model.robot import Robot

    s = settings or IdentifySettings()
    say = progress or (lambda _: None)
    names = list(PARAMETERS) if free is None else list(free)
    for n in names:
        if n not in PARAMETERS:
            raise ValueError(f"unknown parameter {n!r} in `free`; choose from {list(PARAMETERS)}")
    use = (("frame" in rows), ("ball" in rows))
    bad_rows = [r for r in rows if r not in ("frame", "ball")]
    if bad_rows or not any(use):
        raise ValueError(f"`rows` must name 'frame' and/or 'ball', got {list(rows)!r}")
    if not runs:
        raise ValueError("give at least one log")
    robot = Robot(config.params)
    r = robot.params.rolling_radius
    f_reg = momentum_regressor(robot)
    opts = loop_options(config.loop, realistic=True)
    cfg_vals = {
        "frame_inertia": config.params.frame_inertia,
        "ball_mass": config.params.ball.mass,
        "ball_inertia": config.params.ball.inertia,
        "coulomb_forward": opts.coulomb,
        "coulomb_backward": opts.coulomb
        if opts.coulomb_backward is None
        else opts.coulomb_backward,
        "viscous": opts.viscous,
        "camera_latency": opts.camera_latency,
    }
    p_cfg = np.array([cfg_vals[n] for n in _LS])
    k_cfg = p_cfg[2] / (p_cfg[1] * r**2)
    free_ls = {j for j, n in enumerate(_LS) if n in names}
    latency = cfg_vals["camera_latency"]
    n_logs = len(runs)

    d, info = _build(runs, robot, latency, s, f_reg)
    if not use[0]:
        d.ok1[:] = False
    if not use[1]:
        d.ok2[:] = False
    frame_only = tuple(not i["ball"] for i in info)
    fo_rows = np.array(frame_only)[d.log]
    notes: dict[int, str] = {}
    reasons: dict[int, str] = {}
    if not (np.any(d.ok1) or np.any(d.ok2)):
        raise LogError(
            "no interval of the logs is usable (samples dropped: "
            f"{[i['samples_dropped'] for i in info]}): the frame is slower than "
            f"{s.min_speed:g} rad/s, or the camera loses the ball, everywhere; record runs "
            "with motion"
        )

    # The plan: which stage fits what (module docstring, step 6).
    has1, has2 = bool(np.any(d.ok1)), bool(np.any(d.ok2))
    fric: list[int] = [j for j in (3, 4, 5) if j in free_ls]
    mixed = any(frame_only) and not all(frame_only)
    stage_a: list[int] = []
    if fric and mixed and np.any(d.ok1 & fo_rows):
        stage_a = ([0] if 0 in free_ls else []) + fric
        stage_a = [
            j
            for j in stage_a
            if j not in _unseen(d, stage_a, d.ok1 & fo_rows, np.ones(n_logs), d.a1)
        ]
        for j in fric:
            notes[j] = "from the frame rows of the frame-only runs (first stage)"
    ratio = has2 and bool(np.any(d.a2[d.ok2, 2] != 0))
    m_free, jb_free = 1 in free_ls, 2 in free_ls
    jb_ratio = ratio and jb_free
    m_ratio = ratio and m_free and not jb_free
    frame: list[int] = []
    if has1:
        frame = [0] if 0 in free_ls else []
        if ratio:
            if m_free and jb_free:
                frame.append(1)
        else:
            frame += [j for j in (1, 2) if j in free_ls]
        frame += [j for j in fric if j not in stage_a]
        a_chk = d.a1.copy()
        if jb_ratio:
            a_chk[:, 1] = a_chk[:, 1] + k_cfg * r**2 * a_chk[:, 2]
        for j in _unseen(d, frame, d.ok1, np.ones(n_logs), a_chk):
            frame.remove(j)
            reasons[j] = "the data do not see it (no samples excite it, or it moves with others)"
    for j in free_ls - set(stage_a) - set(frame):
        if j in reasons or (j == 2 and jb_ratio) or (j == 1 and m_ratio):
            continue
        if j == 1 and ratio:
            reasons[j] = (
                "not identifiable from these rows: the ball row fixes only the ratio "
                "J_b / (m r^2), and no frame row (against the torque) sees the mass; "
                "J_b is the ratio times the config's mass"
            )
        elif j in (3, 4, 5) and stage_a:
            reasons[j] = "the frame-only runs do not see it (no samples excite it)"
        else:
            reasons[j] = "the data do not see it (no samples excite it, or it moves with others)"
    plan = _Plan(tuple(stage_a), ratio, tuple(frame), jb_ratio, m_ratio, frame_only)

    def start_weights(dd: _Design) -> tuple[FloatArray, FloatArray]:
        w0 = _weights(dd, _fit(dd, plan, p_cfg, (np.ones(n_logs),) * 2, r), n_logs, None)
        return _weights(dd, _fit(dd, plan, p_cfg, w0, r), n_logs, w0)

    w = start_weights(d)
    scan = None
    lat_reason = ""
    if ("camera_latency" in names and has2) or (
        "camera_latency" in names and has1 and not all(frame_only)
    ):
        lo, hi, step = s.latency_range
        grid = np.arange(lo, hi + 0.5 * step, step)
        cost = []
        for kk, lat in enumerate(grid):
            say(f"latency {lat * 1e3:.1f} ms ({kk + 1}/{len(grid)})")
            dl, _ = _build(runs, robot, float(lat), s, f_reg)
            dl.ok1 &= use[0]
            dl.ok2 &= use[1]
            f = _fit(dl, plan, p_cfg, w, r)
            c = 0.0
            if np.any(dl.ok1):
                c += float(np.mean((w[0][dl.log] * f.r1)[dl.ok1] ** 2))
            if np.any(dl.ok2):
                c += float(np.mean((w[1][dl.log] * f.e2)[dl.ok2] ** 2))
            cost.append(c)
        cost_a = np.array(cost)
        kk = int(np.argmin(cost_a))
        latency = float(grid[kk])
        if 0 < kk < len(grid) - 1:
            c0, c1, c2 = cost_a[kk - 1], cost_a[kk], cost_a[kk + 1]
            den = c0 - 2 * c1 + c2
            if den > 0:
                latency = float(grid[kk] + 0.5 * step * (c0 - c2) / den)
        elif len(grid) > 1:
            lat_reason = (
                f"the fit's cost is lowest at the end of the scanned range "
                f"({lo * 1e3:g} to {hi * 1e3:g} ms): widen latency_range"
            )
        scan = (grid, cost_a)
        d, info = _build(runs, robot, latency, s, f_reg)
        d.ok1 &= use[0]
        d.ok2 &= use[1]
        w = start_weights(d)
    elif "camera_latency" in names:
        lat_reason = "no camera frames: the latency is not seen"

    # Outliers, per log and row against that log's own spread; then the weights again.
    fit0 = _fit(d, plan, p_cfg, w, r)
    o1, o2 = _outliers(d, fit0, n_logs, s.outlier_sigma)
    d.ok1 &= ~o1
    d.ok2 &= ~o2
    w = _weights(d, _fit(d, plan, p_cfg, w, r), n_logs, w)
    for j, i in enumerate(info):
        i["outliers"] = {
            "frame_row": int(np.count_nonzero(o1 & (d.log == j))),
            "ball_row": int(np.count_nonzero(o2 & (d.log == j))),
        }

    rng_seed = s.seed
    ids = np.unique(d.block)
    where = {b: np.flatnonzero(d.block == b) for b in ids}

    def bootstrap(pl: _Plan) -> tuple[FloatArray, float]:
        if s.bootstrap <= 0 or len(ids) < 2:
            return np.full(6, math.nan), math.nan
        say(f"bootstrap ({s.bootstrap} resamples)")
        rng = np.random.default_rng(rng_seed)
        draws, kd = [], []
        for _ in range(s.bootstrap):
            pick = rng.choice(ids, size=len(ids), replace=True)
            sel = np.concatenate([where[b] for b in pick])
            f = _fit(d, pl, p_cfg, w, r, sel=sel)
            draws.append(f.p)
            kd.append(f.k if f.k is not None else math.nan)
        return np.std(np.array(draws), axis=0, ddof=1), float(np.std(kd, ddof=1))

    def stderr(f: _Fit, boot: FloatArray) -> FloatArray:
        return np.fmax(f.lin, boot)

    fit = _fit(d, plan, p_cfg, w, r)
    boot, k_boot = bootstrap(plan)
    se = stderr(fit, boot)
    scale = "config" if 1 not in plan.frame else "frame row"
    first_mass: tuple[float, float] | None = None
    if 1 in plan.frame:
        m_est, m_se = float(fit.p[1]), float(se[1])
        rel = abs(m_se / m_est) if m_est != 0 else math.inf
        if rel > REL_SE_BOUND or not m_est > 0:
            # The frame row does not determine the scale: keep the mass at the config and
            # solve again (J_b = k m_cfg r^2; J_f then absorbs a wrong config mass).
            first_mass = (m_est, m_se)
            frame2 = tuple(j for j in plan.frame if j != 1)
            plan = replace(plan, frame=frame2, jb_ratio=plan.ratio and jb_free)
            fit = _fit(d, plan, p_cfg, w, r)
            boot, k_boot = bootstrap(plan)
            se = stderr(fit, boot)
            scale = "config"
    p = fit.p
    k = fit.k
    k_se = float(np.fmax(fit.k_lin, k_boot)) if k is not None else math.nan
    # The model's consistency: the same fit on intervals CONSISTENCY_FACTOR times longer.
    # A right model gives the same numbers up to noise; the difference is added to the
    # standard error (it is what the noise-only errors miss: biases of the model).
    say("consistency: the fit on longer intervals")
    s_long = replace(s, interval_s=s.interval_s * CONSISTENCY_FACTOR)
    try:
        d_long: _Design | None = _build(runs, robot, latency, s_long, f_reg, 1.0)[0]
    except LogError:
        d_long = None
    if d_long is not None:
        d_long.ok1 &= use[0]
        d_long.ok2 &= use[1]
    if (
        d_long is not None
        and (not plan.frame or np.any(d_long.ok1))
        and (not plan.ratio or np.any(d_long.ok2))
    ):
        wl = _weights(d_long, _fit(d_long, plan, p_cfg, w, r), n_logs, w)
        fl = _fit(d_long, plan, p_cfg, wl, r)
        sys_p = np.abs(fl.p - p)
        se = np.sqrt(se**2 + sys_p**2)
        if k is not None and fl.k is not None:
            k_se = math.hypot(k_se, fl.k - k)
    else:
        se = np.full(6, math.inf)
        k_se = math.inf

    # Fit quality, before (config) and after, on the rows used.
    def ball_parts(pp: FloatArray) -> tuple[FloatArray, FloatArray]:
        q = pp[:3] / pp[1]
        return d.mom2[d.ok2] @ q, -(d.a2[d.ok2, :3] - d.mom2[d.ok2]) @ q

    p_after = p.copy()
    if k is not None and not (1 in plan.frame or plan.jb_ratio or plan.m_ratio):
        p_after[2] = k * p_after[1] * r**2  # the ratio the ball row found
    corr_before = (
        _corr(d.u[d.ok1], d.a1[d.ok1] @ p_cfg),
        _corr(*ball_parts(p_cfg)) if has2 else math.nan,
    )
    corr_after = (
        _corr(d.u[d.ok1], d.a1[d.ok1] @ p),
        _corr(*ball_parts(p_after)) if has2 and p_after[1] > 0 else math.nan,
    )

    def rms(x: FloatArray) -> float:
        return float(np.sqrt(np.mean(x**2))) if len(x) else math.nan

    e_before = d.a2[d.ok2, 1] + k_cfg * r**2 * d.a2[d.ok2, 2]
    resid = {
        "before": (rms(d.a1[d.ok1] @ p_cfg - d.u[d.ok1]), rms(e_before)),
        "after": (rms(fit.r1[d.ok1]), rms(fit.e2[d.ok2])),
    }
    lowers = [
        not (corr_after[i] >= corr_before[i] - CORRELATION_TOL)
        if math.isfinite(corr_before[i])
        else False
        for i in (0, 1)
    ]

    def lowered(row: int) -> str:
        name = ("frame", "ball")[row]
        return (
            f"the fit lowers the {name} row's correlation with the data "
            f"({corr_before[row]:.4f} -> {corr_after[row]:.4f})"
        )

    # The rules (module docstring, step 9).
    est: dict[str, Estimate] = {}
    estimated = set(plan.stage_a) | set(plan.frame)
    if plan.jb_ratio:
        estimated.add(2)
    if plan.m_ratio:
        estimated.add(1)
    for j, n in enumerate(_LS):
        is_free = j in free_ls
        if not is_free:
            est[n] = Estimate(
                n,
                PARAMETERS[n],
                float(p_cfg[j]),
                None,
                None,
                float(p_cfg[j]),
                False,
                False,
                "not free: kept at the config",
            )
            continue
        value: float | None = float(p[j]) if j in estimated else None
        err: float | None = float(se[j]) if j in estimated and math.isfinite(se[j]) else None
        why = reasons.get(j, "")
        note = notes.get(j, "")
        if j == 1 and first_mass is not None:
            value, err = first_mass
            rel = abs(err / value) if value else math.inf
            why = (
                f"the frame row does not determine it (relative standard error "
                f"{rel:.0%}, bound {REL_SE_BOUND:.0%})"
                if value > 0
                else _physical(1, value, p, config, s)
            )
            note = "kept at the config; the other parameters are solved again with it"
        if j == 1 and plan.m_ratio:
            note = "from the ball row's ratio and the config's ball inertia"
        if j == 2 and plan.jb_ratio:
            note = "from the ball row's ratio and the " + (
                "frame row's ball mass" if 1 in plan.frame else "config's ball mass"
            )
        if j == 0 and first_mass is not None:
            note = "with the ball mass at the config (the frame row does not separate them)"
        if not why and value is None:
            why = "not estimated from these logs"
        if not why and value is not None:
            if err is None:
                why = "no standard error (too few intervals for the bootstrap)"
            elif value == 0 or abs(err / value) >= REL_SE_BOUND:
                rel = abs(err / value) if value else math.inf
                why = f"relative standard error {rel:.0%}, above the {REL_SE_BOUND:.0%} bound"
        if not why and value is not None:
            why = _physical(j, value, p, config, s)
        if not why:
            from_ball = j == 2 or (j == 1 and plan.m_ratio)
            from_frame = (
                j in estimated
                and not (j == 2 and 1 not in plan.frame)
                and not (j == 1 and plan.m_ratio)
            )
            if from_ball and lowers[1]:
                why = lowered(1)
            elif from_frame and lowers[0]:
                why = lowered(0)
            elif j == 2 and 1 in plan.frame and lowers[0]:
                why = lowered(0)
        ok = not why
        est[n] = Estimate(
            n,
            PARAMETERS[n],
            float(value) if ok and value is not None else float(p_cfg[j]),
            value,
            err,
            float(p_cfg[j]),
            True,
            ok,
            why,
            note,
        )
    lat_free = "camera_latency" in names
    lat_se = s.latency_range[2] / 2 if scan is not None else None
    if lat_free and not lat_reason and lat_se is not None and lat_se > LATENCY_SE_BOUND:
        lat_reason = (
            f"the scan's resolution {lat_se * 1e3:g} ms is above the {LATENCY_SE_BOUND * 1e3:g} "
            "ms bound: scan finer"
        )
    lat_ok = lat_free and scan is not None and not lat_reason
    est["camera_latency"] = Estimate(
        "camera_latency",
        "s",
        latency if lat_ok else cfg_vals["camera_latency"],
        latency if scan is not None else None,
        lat_se,
        cfg_vals["camera_latency"],
        lat_free,
        lat_ok,
        lat_reason if lat_free else "not free: kept at the config",
        "scan of the fit's cost; the error is the scan's resolution" if lat_free else "",
    )
    ratio_est = None
    if k is not None:
        from butterfly_robot.model.parameters import INERTIA_SLACK

        why = ""
        kse = k_se if math.isfinite(k_se) else None
        k_max = 2.0 / 3.0 * (config.params.ball.radius / r) ** 2 * (1 + INERTIA_SLACK)
        if kse is None:
            why = "no standard error"
        elif abs(kse / k) >= REL_SE_BOUND:
            why = f"relative standard error {abs(kse / k):.0%}, above the {REL_SE_BOUND:.0%} bound"
        elif not k > 0:
            why = f"not physical: {k:.4g}, not positive"
        elif k > k_max:
            why = f"not physical: above the thin shell's 2/3 (R_b / r)^2 = {k_max:.4g}"
        elif lowers[1]:
            why = lowered(1)
        ratio_est = Estimate(
            "ball_inertia_ratio",
            "-",
            k if not why else float(k_cfg),
            k,
            kse,
            float(k_cfg),
            True,
            not why,
            why,
            "from the ball rows alone (scale-free)",
        )

    # Per log: kind, rows used, weights, and share of each row's weighted data.
    tot1 = float(np.sum((w[0][d.log] * d.u)[d.ok1] ** 2)) or 1.0
    tot2 = float(np.sum((w[1][d.log] * d.a2[:, 1])[d.ok2] ** 2)) or 1.0
    logs = []
    for j, (run, i) in enumerate(zip(runs, info, strict=True)):
        m1, m2 = d.ok1 & (d.log == j), d.ok2 & (d.log == j)
        logs.append(
            {
                **run.summary(),
                **i,
                "frame_rows_used": int(np.count_nonzero(m1)),
                "ball_rows_used": int(np.count_nonzero(m2)),
                "weight_frame_row": float(w[0][j]) if np.any(m1) else None,
                "weight_ball_row": float(w[1][j]) if np.any(m2) else None,
                "share_frame_row": float(np.sum((w[0][j] * d.u[m1]) ** 2)) / tot1,
                "share_ball_row": float(np.sum((w[1][j] * d.a2[m2, 1]) ** 2)) / tot2,
            }
        )
    dropped = {
        "samples": {
            key: sum(i["samples_dropped"][key] for i in info)
            for key in ("edge", "camera_gap", "slow_frame")
        },
        "outlier_intervals": {
            "frame_row": int(np.count_nonzero(o1)),
            "ball_row": int(np.count_nonzero(o2)),
        },
    }
    bp = ball_parts(p_after) if has2 and p_after[1] > 0 else (np.zeros(0), np.zeros(0))
    series = {
        "frame_t": d.t[d.ok1],
        "frame_measured": d.u[d.ok1],
        "frame_predicted": d.a1[d.ok1] @ p,
        "ball_t": d.t[d.ok2],
        "ball_measured": bp[0],
        "ball_predicted": bp[1],
    }
    if scale == "config" and ratio:
        scale_text = "config: the ball mass is the config's (the frame row does not fix it)"
        if m_ratio:
            scale_text = "config: the ball inertia is the config's"
    elif scale == "frame row":
        scale_text = "frame row: the ball mass from the torque, J_b = ratio m r^2"
    else:
        scale_text = "config"
    return IdentificationResult(
        estimates=est,
        ratio=ratio_est,
        scale=scale_text,
        residual_rms=resid,
        correlation={"before": corr_before, "after": corr_after},
        dropped=dropped,
        used={"frame_row": int(np.count_nonzero(d.ok1)), "ball_row": int(np.count_nonzero(d.ok2))},
        latency_scan=scan,
        logs=logs,
        series=series,
    )
