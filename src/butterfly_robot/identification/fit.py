"""Least squares on both rows of the equations of motion, from recorded runs.

Pipeline, per log (``docs/identification.md``):

1. ``theta`` (encoder) and the torque on a uniform tick grid; the torque applied over a
   tick is held (zero-order hold), so its value at a tick is the mean of the two
   neighbouring commands.
2. ``varphi`` from the camera: each frame's world position rotated into the frame with
   ``theta`` at its capture time (arrival minus the camera latency), interpolated onto
   the tick grid.
3. Velocities by Savitzky-Golay filters (SciPy's ``savgol_filter``, cubic, zero phase):
   ``window_s`` wide for the encoder, ``camera_window_s`` for the camera's ``varphi``
   (about 12 frames at 120 Hz).
4. The equations integrated against a modulating function ``psi = sin^2(pi tau / T)``
   on intervals of ``T = interval_s`` (half overlapping). By parts, the momentum enters
   averaged over the interval and no acceleration is needed: the noise of the
   velocities then barely biases the estimates (errors in the regressor shrink them
   towards zero when they enter sampled).
5. Samples dropped, each with its reason: the filter's edges, gaps of the camera (the
   ball lost), a frame that turns slower than ``min_speed`` (the sign of the Coulomb
   friction is undefined there), and outliers of a first fit.
6. Weighted least squares on both rows at once; each log's rows are weighted by the
   inverse of their residual spread. With frame-only runs (no camera), the friction
   comes from them first, then the inertias from all runs with the friction fixed.
   Parameters the data cannot separate are found from the singular values and
   reported as not identifiable, not as numbers.
7. The camera latency by a scan of the fit's cost, refined by a parabola.
8. Standard errors by a moving-block bootstrap (blocks of ``block_s``), which keeps the
   correlation that the smoothing puts between neighbouring samples.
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

__all__ = ["PARAMETERS", "Estimate", "IdentificationResult", "IdentifySettings", "identify"]

FloatArray = NDArray[np.float64]

#: Identifiable parameters: name -> (unit, column in the regressor).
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


@dataclass(frozen=True)
class IdentifySettings:
    """How the logs are smoothed, which samples are used, how the latency is scanned.

    Parameters
    ----------
    window_s : float
        Width of the Savitzky-Golay filter that gives the velocities (s).
    interval_s : float
        Length of the intervals over which the equations are integrated (s).
    polyorder : int
        Its polynomial order.
    min_speed : float
        Samples with ``|theta_dot|`` below it (rad/s) are dropped.
    gap_s : float
        A grid point farther than this (s) from a camera frame is in a gap (dropped).
    outlier_sigma : float
        Residuals beyond this many robust standard deviations are outliers (dropped).
    latency_range : tuple of float
        Scanned camera latencies (s): ``(lo, hi, step)``.
    bootstrap : int
        Bootstrap resamples for the standard errors.
    block_s : float
        Block length of the moving-block bootstrap (s).
    seed : int
        Seed of the bootstrap.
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

    def __post_init__(self) -> None:
        for key in ("window_s", "interval_s", "min_speed", "gap_s", "outlier_sigma", "block_s"):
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
    """One parameter: estimate, standard error, or why it is not identifiable."""

    name: str
    unit: str
    value: float | None
    stderr: float | None
    config_value: float
    free: bool
    identifiable: bool
    note: str = ""

    def to_dict(self) -> dict[str, Any]:
        return {
            "value": self.value,
            "stderr": self.stderr,
            "unit": self.unit,
            "config_value": self.config_value,
            "free": self.free,
            "identifiable": self.identifiable,
            **({"note": self.note} if self.note else {}),
        }


@dataclass(frozen=True, eq=False)
class IdentificationResult:
    """Estimates, fit quality before (config values) and after, and what was dropped.

    Attributes
    ----------
    estimates : dict of Estimate
        By name (:data:`PARAMETERS`).
    ball_inertia_ratio : float or None
        ``J_b / (m r^2)`` (``r``: rolling radius), what the ball row sees.
    residual_rms : dict
        ``{"before": (frame, ball), "after": (frame, ball)}`` (N m).
    correlation : dict
        Correlation of measured and predicted, per row, before and after.
    dropped : dict
        Samples dropped, by reason; ``used`` the samples of the fit.
    latency_scan : tuple of ndarray
        Scanned latencies (s) and the fit's cost at each.
    series : dict of ndarray
        For the figure: time, measured and predicted of both rows (after).
    """

    estimates: dict[str, Estimate]
    ball_inertia_ratio: float | None
    residual_rms: dict[str, tuple[float, float]]
    correlation: dict[str, tuple[float, float]]
    dropped: dict[str, int]
    used: int
    latency_scan: tuple[FloatArray, FloatArray] | None
    logs: list[dict[str, Any]]
    series: dict[str, FloatArray] = field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        return {
            "estimates": {k: e.to_dict() for k, e in self.estimates.items()},
            "ball_inertia_ratio_Jb_over_m_r2": self.ball_inertia_ratio,
            "residual_rms_Nm": {k: list(v) for k, v in self.residual_rms.items()},
            "correlation": {k: list(v) for k, v in self.correlation.items()},
            "samples_used": self.used,
            "samples_dropped": self.dropped,
            "logs": self.logs,
        }

    def config(self, base: Any) -> Any:
        """``base`` (a RobotConfig) with the identified values: ``[ball]``, ``[frame]``
        inertia, and the ``[loop]`` friction and camera latency."""
        from butterfly_robot.config import RobotConfig

        e = self.estimates
        doc = base.to_dict()

        def val(name: str) -> float | None:
            est = e[name]
            return est.value if est.free and est.identifiable else None

        for name in ("ball_mass", "ball_inertia", "frame_inertia"):
            v = val(name)
            if v is not None and not v > 0:
                raise ValueError(
                    f"the identified {name} is {v:.4g}, not positive: the logs do not determine "
                    "it (too short, or too little motion); record longer runs or leave it out "
                    "of --free"
                )
        if val("ball_mass") is not None:
            doc["ball"]["mass"] = val("ball_mass")
        if val("ball_inertia") is not None:
            from butterfly_robot.model.parameters import INERTIA_SLACK, thin_shell_inertia

            jb = val("ball_inertia")
            mass = doc["ball"]["mass"]
            bound = thin_shell_inertia(mass, doc["ball"]["radius"])
            if jb is not None and jb > bound * (1 + INERTIA_SLACK):
                raise ValueError(
                    f"the identified ball inertia {jb:.4g} kg m^2 is above 2/3 m R_b^2 = "
                    f"{bound:.4g} kg m^2, the most a ball of this mass and radius can have: "
                    "the estimate is off (see its standard error) or the config's ball mass or "
                    "radius is wrong; leave ball_inertia out of --free to export"
                )
            doc["ball"]["inertia"] = jb
        if val("frame_inertia") is not None:
            doc["frame"]["inertia"] = val("frame_inertia")
        loop = dict(doc.get("loop", {}))
        for name, key in (
            ("coulomb_forward", "coulomb_friction_Nm"),
            ("coulomb_backward", "coulomb_friction_backward_Nm"),
            ("viscous", "viscous_friction_Nms"),
            ("camera_latency", "camera_latency_s"),
        ):
            v = val(name)
            if v is not None:
                loop[key] = max(v, 0.0)
        if loop:
            doc["loop"] = loop
        return RobotConfig.from_dict(doc)

    def figure(self) -> Any:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        s = self.series
        fig, ax = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
        for a, row, title in (
            (ax[0], "frame", "frame row (N m s)"),
            (ax[1], "ball", "ball row (N m s)"),
        ):
            a.plot(s["t"], s[f"{row}_measured"], lw=0.8, label="measured")
            a.plot(s["t"], s[f"{row}_predicted"], lw=0.8, label="predicted (identified)")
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
    keep: NDArray[np.bool_]
    ball: bool  # False: a frame-only run (no camera frames)


def _savgol(y: FloatArray, dt: float, s: IdentifySettings) -> tuple[FloatArray, ...]:
    from scipy.signal import savgol_filter

    n = max(s.polyorder + 2, round(s.window_s / dt))
    n += 1 - n % 2
    return tuple(
        savgol_filter(y, n, s.polyorder, deriv=d, delta=dt, mode="interp") for d in (0, 1, 2)
    )


def _prepare(
    run: RecordedRun, robot: Any, latency: float, s: IdentifySettings, dropped: dict[str, int]
) -> _Prepared:
    t = run.t
    dt = float(np.median(np.diff(t)))
    grid = np.arange(t[0], t[-1] + 0.5 * dt, dt)
    theta = np.interp(grid, t, run.theta)
    # Zero-order hold: the torque u_k acts over [t_k, t_k+1).
    u = run.torque[np.clip(np.searchsorted(t, grid, side="right") - 1, 0, len(t) - 1)]
    th, th_d, _ = _savgol(theta, dt, s)
    cam = np.isfinite(run.camera_x) & np.isfinite(run.camera_y)
    half = max(s.polyorder + 2, round(s.window_s / dt)) // 2 + 1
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
                f"{run.source}: {np.count_nonzero(cam)} camera frames; the ball row and the "
                "camera latency need the ball's position (at least 10 frames; a frame-only "
                "run has none)"
            )
        tc = run.t[cam] - latency
        th_c = np.interp(tc, grid, th)
        x, y = run.camera_x[cam], run.camera_y[cam]
        c, sn = np.cos(th_c), np.sin(th_c)
        varphi_c = np.unwrap(np.arctan2(c * x + sn * y, -sn * x + c * y))
        order = np.argsort(tc)
        tc, varphi_c = tc[order], varphi_c[order]
        keep_frames = np.concatenate([[True], np.diff(tc) > 0])
        varphi = np.interp(grid, tc[keep_frames], varphi_c[keep_frames])
        vp, vp_d, _ = _savgol(varphi, dt, replace(s, window_s=s.camera_window_s))
        edge |= (grid < tc[0] + s.window_s) | (grid > tc[-1] - s.window_s)
        idx = np.searchsorted(tc, grid)
        left = np.abs(grid - tc[np.clip(idx - 1, 0, len(tc) - 1)])
        right = np.abs(tc[np.clip(idx, 0, len(tc) - 1)] - grid)
        gap = np.minimum(left, right) > s.gap_s
        phi = robot.dynamics.geometry.phi_from_varphi(vp)
        xi = np.stack([th, phi, th_d, vp_d], axis=1)
    slow = np.abs(th_d) < s.min_speed
    keep = ~(edge | gap | slow)
    dropped["edge"] = dropped.get("edge", 0) + int(np.count_nonzero(edge))
    if ball:
        dropped["camera_gap"] = dropped.get("camera_gap", 0) + int(np.count_nonzero(gap & ~edge))
    dropped["slow_frame"] = dropped.get("slow_frame", 0) + int(
        np.count_nonzero(slow & ~edge & ~gap)
    )
    return _Prepared(grid, xi, u, keep, ball=ball)


def _columns(
    prep: _Prepared, f_mom: Any, s: IdentifySettings
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, NDArray[np.bool_], FloatArray]:
    """Rows of the equations integrated over intervals of ``interval_s`` (half
    overlapping): frame row (k, 6), ball row (k, 6), integrated torque (k,), the
    intervals' mid times, which intervals are whole (no dropped sample), and the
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
    bad = np.concatenate([[0], np.cumsum(~prep.keep)])
    whole = (bad[ends + 1] - bad[starts]) == 0
    mid = 0.5 * (prep.t[starts] + prep.t[ends])
    return a1, a2, torque, mid, whole, mom2


@dataclass
class _Design:
    a1: FloatArray
    a2: FloatArray
    u: FloatArray
    t: FloatArray
    block: NDArray[np.int64]
    log: NDArray[np.int64]  # which log each row comes from
    mom2: FloatArray  # the momentum part of the ball row (k, 3)

    def take(self, keep: NDArray[np.bool_]) -> _Design:
        return _Design(
            self.a1[keep],
            self.a2[keep],
            self.u[keep],
            self.t[keep],
            self.block[keep],
            self.log[keep],
            self.mom2[keep],
        )


#: Row weights per log: (frame row, ball row), each an array over the logs.
_Weights = tuple[FloatArray, FloatArray]


def _build(
    runs: Sequence[RecordedRun],
    robot: Any,
    latency: float,
    s: IdentifySettings,
    f_reg: Any,
    dropped: dict[str, int],
) -> _Design:
    parts: list[tuple[Any, ...]] = []
    t_off = 0.0
    block0 = 0
    for run in runs:
        prep = _prepare(run, robot, latency, s, dropped)
        a1, a2, u, mid, k, mom2 = _columns(prep, f_reg, s)
        tt = mid[k] - prep.t[0]
        blocks = block0 + np.floor(tt / s.block_s).astype(np.int64)
        block0 = int(blocks.max()) + 1 if blocks.size else block0
        parts.append(
            (
                a1[k],
                a2[k],
                u[k],
                tt + t_off,
                blocks,
                np.full(int(np.count_nonzero(k)), len(parts), dtype=np.int64),
                mom2[k],
            )
        )
        t_off += float(prep.t[-1] - prep.t[0])
    return _Design(*(np.concatenate([p[i] for p in parts]) for i in range(7)))


def _solve(
    d: _Design,
    free: list[int],
    p_fixed: FloatArray,
    w: _Weights,
    rows: tuple[bool, bool],
    sel: NDArray[np.int64] | None = None,
) -> FloatArray:
    a1, a2, u, lg = d.a1, d.a2, d.u, d.log
    if sel is not None:
        a1, a2, u, lg = a1[sel], a2[sel], u[sel], lg[sel]
    w1, w2 = w[0][lg][:, None], w[1][lg][:, None]
    fixed = [j for j in range(6) if j not in free]
    blocks_a, blocks_b = [], []
    if rows[0]:
        blocks_a.append(w1 * a1[:, free])
        blocks_b.append(w1[:, 0] * (u - a1[:, fixed] @ p_fixed[fixed]))
    if rows[1]:
        blocks_a.append(w2 * a2[:, free])
        blocks_b.append(w2[:, 0] * (0.0 - a2[:, fixed] @ p_fixed[fixed]))
    a = np.vstack(blocks_a)
    b = np.concatenate(blocks_b)
    scale = np.linalg.norm(a, axis=0)
    scale[scale == 0] = 1.0
    x, *_ = np.linalg.lstsq(a / scale, b, rcond=None)
    p = p_fixed.copy()
    p[free] = x / scale
    return p


def _residuals(d: _Design, p: FloatArray) -> tuple[FloatArray, FloatArray]:
    return d.a1 @ p - d.u, d.a2 @ p


def _unseen(
    d: _Design,
    free: list[int],
    p_fixed: FloatArray,
    w: _Weights,
    rows: tuple[bool, bool],
) -> tuple[list[int], bool]:
    """Free columns the data cannot see, and whether the problem has no scale (no torque
    and nothing fixed in the rows used)."""
    parts = []
    if rows[0]:
        parts.append(w[0][d.log][:, None] * d.a1[:, free])
    if rows[1]:
        parts.append(w[1][d.log][:, None] * d.a2[:, free])
    a = np.vstack(parts)
    norms = np.linalg.norm(a, axis=0)
    zero = [free[j] for j in range(len(free)) if norms[j] == 0]
    nz = [j for j in range(len(free)) if norms[j] > 0]
    if not nz:
        return zero, False
    an = a[:, nz] / norms[nz]
    _, sv, vt = np.linalg.svd(an, full_matrices=False)
    weak = []
    for k in np.flatnonzero(sv < RANK_TOL * sv[0]):
        weak += [free[nz[j]] for j in np.flatnonzero(np.abs(vt[k]) > 0.3)]
    fixed = [j for j in range(6) if j not in free]
    rhs = []
    if rows[0]:
        rhs.append(d.u - d.a1[:, fixed] @ p_fixed[fixed])
    if rows[1]:
        rhs.append(-(d.a2[:, fixed] @ p_fixed[fixed]))
    homogeneous = not np.any(np.concatenate(rhs))
    return sorted(set(zero + weak)), homogeneous


@dataclass
class _Stage:
    p: FloatArray
    se: FloatArray
    notes: dict[int, str]
    solved: list[int]
    design: _Design
    ratio: float | None
    outliers: int


def _core(
    d: _Design,
    free_ls: list[int],
    p_cfg: FloatArray,
    w: _Weights,
    use: tuple[bool, bool],
    s: IdentifySettings,
    robot: Any,
    say: Callable[[str], None],
) -> _Stage:
    """One least-squares stage: what is not seen, the fit, outliers, the bootstrap."""
    unseen, homogeneous = _unseen(d, free_ls, p_cfg, w, use)
    notes: dict[int, str] = {}
    for j in unseen:
        notes[j] = "the data do not see it (no samples excite it, or it moves with others)"
    ratio = None
    solve_free = [j for j in free_ls if j not in unseen]
    if homogeneous:
        # Without a torque (or a fixed mass) in the rows, only ratios are seen.
        ball = [j for j in solve_free if j in (1, 2)]
        if len(ball) == 2:
            a = d.a2[:, [1, 2]]
            _, _, vt = np.linalg.svd(a / np.linalg.norm(a, axis=0), full_matrices=False)
            v = vt[-1] / np.linalg.norm(a, axis=0)
            r = robot.params.rolling_radius
            ratio = float(v[1] / (v[0] * r**2))
        for j in solve_free:
            notes[j] = (
                "not identifiable from these rows: without the torque the ball row "
                "fixes only the ratio J_b / (m r^2)"
            )
        solve_free = []
    p = _solve(d, solve_free, p_cfg, w, use) if solve_free else p_cfg.copy()
    # Outliers of this fit, then the final fit without them.
    r1, r2 = _residuals(d, p)
    out = np.zeros(len(d.u), dtype=bool)
    # On the weighted residuals: each log's rows in units of their own spread.
    for r, on in ((w[0][d.log] * r1, use[0]), (w[1][d.log] * r2, use[1])):
        if on:
            mad = 1.4826 * np.median(np.abs(r - np.median(r)))
            out |= np.abs(r - np.median(r)) > s.outlier_sigma * max(mad, 1e-300)
    n_out = int(np.count_nonzero(out))
    if np.any(out):
        keep = ~out
        d = d.take(keep)
        if solve_free:
            p = _solve(d, solve_free, p_cfg, w, use)
    # Moving-block bootstrap of the least squares.
    se = np.full(6, math.nan)
    if solve_free and s.bootstrap > 0:
        say(f"bootstrap ({s.bootstrap} resamples)")
        rng = np.random.default_rng(s.seed)
        ids = np.unique(d.block)
        where = {b: np.flatnonzero(d.block == b) for b in ids}
        draws = []
        for _ in range(s.bootstrap):
            pick = rng.choice(ids, size=len(ids), replace=True)
            sel = np.concatenate([where[b] for b in pick])
            draws.append(_solve(d, solve_free, p_cfg, w, use, sel=sel))
        se = np.std(np.array(draws), axis=0, ddof=1)
    return _Stage(p, se, notes, solve_free, d, ratio, n_out)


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
        One or more logs (e.g. runs that turn the frame both ways, for both Coulomb
        frictions).
    config : RobotConfig
        Values of the parameters that are not free, and the start of the latency scan's
        neighbourhood; the geometry (frame contour, ball radius) is taken as known.
    free : sequence of str
        Names from :data:`PARAMETERS` to estimate (default: all).
    rows : sequence of str
        ``"frame"`` (the actuated row, against the torque) and/or ``"ball"`` (the
        unactuated row).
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
    free_ls = [j for j, n in enumerate(_LS) if n in names]
    latency = cfg_vals["camera_latency"]

    def fit_at(lat: float, w: _Weights, drop: dict[str, int]) -> tuple[_Design, FloatArray]:
        d = _build(runs, robot, lat, s, f_reg, drop)
        return d, _solve(d, free_ls, p_cfg, w, use)

    # Row weights: the inverse spread of each row's residual in a first fit at the
    # config's latency (the ball row's from the runs that have the ball).
    ones = np.ones(len(runs))
    d0, p0 = fit_at(latency, (ones, ones), {})
    r1, r2 = _residuals(d0, p0)
    has_ball = np.any(d0.a2 != 0, axis=1)
    w1, w2 = ones.copy(), ones.copy()
    for j in range(len(runs)):
        mine = d0.log == j
        sd1 = float(np.std(r1[mine])) if np.any(mine) else 0.0
        sd2 = float(np.std(r2[mine])) if np.any(mine & has_ball) else 0.0
        w1[j] = 1.0 / sd1 if sd1 > 0 else 1.0
        w2[j] = 1.0 / sd2 if sd2 > 0 else 1.0
    w = (w1, w2)
    scan = None
    if "camera_latency" in names and np.any(has_ball):
        lo, hi, step = s.latency_range
        grid = np.arange(lo, hi + 0.5 * step, step)
        cost = []
        for k, lat in enumerate(grid):
            say(f"latency {lat * 1e3:.1f} ms ({k + 1}/{len(grid)})")
            d, p = fit_at(float(lat), w, {})
            r1, r2 = _residuals(d, p)
            cost.append(
                float(((w[0][d.log] * r1) ** 2).mean()) * use[0]
                + float(((w[1][d.log] * r2) ** 2).mean()) * use[1]
            )
        cost_a = np.array(cost)
        k = int(np.argmin(cost_a))
        latency = float(grid[k])
        if 0 < k < len(grid) - 1:
            c0, c1, c2 = cost_a[k - 1], cost_a[k], cost_a[k + 1]
            den = c0 - 2 * c1 + c2
            if den > 0:
                latency = float(grid[k] + 0.5 * step * (c0 - c2) / den)
        scan = (grid, cost_a)
    dropped: dict[str, int] = {}
    d = _build(runs, robot, latency, s, f_reg, dropped)
    p_before = p_cfg
    r1b, r2b = _residuals(d, p_before)
    # Two stages when the logs allow: the friction from the frame-only runs (clean: no
    # ball velocity in their rows), then the inertias from all runs with it fixed.
    frame_only = np.array([not np.any(np.isfinite(r.camera_x)) for r in runs])
    fric = [j for j in free_ls if j >= 3]
    stage1 = None
    if fric and frame_only.any() and (~frame_only).any():
        say("friction from the frame-only runs")
        d1 = d.take(frame_only[d.log])
        stage1 = _core(
            d1, [j for j in free_ls if j in (0, 3, 4, 5)], p_cfg, w, (True, False), s, robot, say
        )
        p_cfg2 = p_cfg.copy()
        for j in fric:
            if j in stage1.solved:
                p_cfg2[j] = stage1.p[j]
        st = _core(d, [j for j in free_ls if j < 3], p_cfg2, w, use, s, robot, say)
        for j in fric:
            st.p[j], st.se[j] = stage1.p[j], stage1.se[j]
            if j in stage1.solved:
                st.solved.append(j)
            elif j in stage1.notes:
                st.notes[j] = stage1.notes[j]
    else:
        st = _core(d, free_ls, p_cfg, w, use, s, robot, say)
    p, se, notes, solve_free, ratio = st.p, st.se, st.notes, st.solved, st.ratio
    dropped["outlier"] = st.outliers + (stage1.outliers if stage1 else 0)
    d = st.design
    r1b, r2b = _residuals(d, p_before)
    r1, r2 = _residuals(d, p)
    if ratio is None and (1 in solve_free or 2 in solve_free) and p[1] != 0:
        ratio = float(p[2] / (p[1] * robot.params.rolling_radius**2))
    est: dict[str, Estimate] = {}
    for j, n in enumerate(_LS):
        is_free = j in free_ls
        ident = is_free and j in solve_free
        est[n] = Estimate(
            n,
            PARAMETERS[n],
            float(p[j]) if ident else (None if is_free else float(p_cfg[j])),
            float(se[j]) if ident else None,
            float(p_cfg[j]),
            is_free,
            ident or not is_free,
            notes.get(j, ""),
        )
    lat_free = "camera_latency" in names
    lat_se = None
    if scan is not None:
        # The scan's resolution: the refined minimum is good to a fraction of a step.
        lat_se = s.latency_range[2] / 2
    est["camera_latency"] = Estimate(
        "camera_latency",
        "s",
        latency,
        lat_se,
        cfg_vals["camera_latency"],
        lat_free,
        True,
        "scan of the fit's cost; the error is the scan's resolution" if lat_free else "",
    )

    def corr(a: FloatArray, b: FloatArray) -> float:
        return float(np.corrcoef(a, b)[0, 1]) if np.std(a) > 0 and np.std(b) > 0 else math.nan

    pred1 = d.a1 @ p
    # Measured ball row: what the model's terms without J_b give, against -J_b's term.
    series = {
        "t": d.t,
        "frame_measured": d.u,
        "frame_predicted": pred1,
        # The ball row: the momentum's change from the measured velocities against the
        # model's forces (gravity, centrifugal), both with the parameters.
        "ball_measured": d.mom2 @ p[:3],
        "ball_predicted": -(d.a2[:, :3] - d.mom2) @ p[:3],
    }
    return IdentificationResult(
        estimates=est,
        ball_inertia_ratio=ratio,
        residual_rms={
            "before": (float(np.sqrt(np.mean(r1b**2))), float(np.sqrt(np.mean(r2b**2)))),
            "after": (float(np.sqrt(np.mean(r1**2))), float(np.sqrt(np.mean(r2**2)))),
        },
        correlation={
            "before": (
                corr(d.u, d.a1 @ p_before),
                corr(d.mom2 @ p_before[:3], -(d.a2[:, :3] - d.mom2) @ p_before[:3]),
            ),
            "after": (corr(d.u, pred1), corr(series["ball_measured"], series["ball_predicted"])),
        },
        dropped=dropped,
        used=len(d.u),
        latency_scan=scan,
        logs=[r.summary() for r in runs],
        series=series,
    )
