r"""The robot's rolling geometry and the camera's pose, from the ball-centre positions.

The camera sees the ball centre in the world. The model puts it at
``Pi(theta) rho(phi; R)``, ``rho = delta_vec + R n`` (``docs/naming.md``), so a camera
frame taken at frame angle ``theta`` tells how far the ball centre is from the frame's
contour. This module fits, to those positions,

* the rolling radius ``R = sqrt(R_b^2 - r_f^2)``, reported as the ball radius ``R_b``
  at the configured half gap (``target="radius"``) or as the half gap ``r_f`` at the
  configured ball radius (``target="gap"``);
* the camera's pose: what it reports for a ball centre at the true world position
  ``w`` (m) is

  .. math:: c = s\,\mathrm{Rot}(a)\,w + (x_0, y_0),

  with the scale ``s`` (1: exact; 1.005 reads every distance 0.5 % long), the rotation
  ``a`` (rad, counter-clockwise positive, like ``theta``) and the offset
  ``(x_0, y_0)`` (m, where the camera puts the axle). The true position of a reading
  is therefore ``w = Rot(-a) (c - (x_0, y_0)) / s``.

Method. Each frame (``x = y = 0``, the loop's "no ball", and NaN excluded) is turned
into the body frame with ``theta`` at its capture time (arrival minus the camera
latency; the encoder interpolated), ``p = Pi(-theta) w``. Its distance from the model's
ball-centre curve is the orthogonal distance: the curve is an offset of the contour,
so the nearest point has the contact angle ``phi`` at which the contour's tangent is
perpendicular to ``p - delta_vec(phi)`` (the same for every ``R``; solved by Newton from
the observed polar angle), and the residual is ``s (n . (p - delta_vec) - R)`` in the
camera's metres. :func:`scipy.optimize.least_squares` minimises the residuals with a
robust loss (``soft_l1``: a lost ball or a wrong detection costs little), the Jacobian
by the envelope theorem (``phi`` is stationary). A weak prior at the config (a
``PRIOR_WIDTH`` per parameter, far wider than any plausible error) keeps directions the
data do not see at the config instead of wandering; it moves an identified parameter
by much less than its standard error.

Uncertainty. The linearized covariance from the inliers' Jacobian (``|r| <= 5`` robust
sigma), and, when asked, a moving-block bootstrap over the frames (whole seconds of
camera frames resampled, so that the errors' correlation in time is kept); the larger
of the two is the standard error. A parameter counts as identified when its standard
error is below its resolution (:data:`RESOLUTION`) and its value is physical. Pairs
whose estimates correlate beyond :data:`CONFOUNDED_CORRELATION` (and, for more than
two, the parameters of a small eigenvalue of the correlation matrix) are reported as
confounded, with what the data do see: the distance of the ball centre from the
camera's origin at the median position (``seen_distance``), and each of the pair fitted
alone with the others exact (``alternatives``).

What the camera must see: with full revolutions of the frame and the ball passing the
whole contour, scale, rotation, offset and radius are separated (a scale multiplies
the ball centre's distance from the axle, 0.085 to 0.16 m, while the radius adds to it
along the normal; the offset turns with ``theta`` in the body frame). With the ball
rocking in one place (a still frame) only the distance there is seen: scale, radius
and the offset along it are confounded.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from butterfly_robot.errors import ConvergenceError
from butterfly_robot.logs import RecordedRun

__all__ = [
    "CAMERA_PARAMETERS",
    "GEOMETRY_TARGETS",
    "GeometryEstimate",
    "GeometryResult",
    "GeometrySettings",
    "camera_positions",
    "fit_geometry",
]

FloatArray = NDArray[np.float64]

#: What the rolling radius is reported as: the ball radius at the configured half gap,
#: or the half gap at the configured ball radius.
GEOMETRY_TARGETS = ("radius", "gap")
#: The camera's pose parameters that can be fitted.
CAMERA_PARAMETERS = ("scale", "rotation", "offset_x", "offset_y")
#: Internal parameter order: rolling radius first, then the camera.
_ALL = ("rolling_radius", *CAMERA_PARAMETERS)
_UNITS = {
    "rolling_radius": "m",
    "scale": "-",
    "rotation": "rad",
    "offset_x": "m",
    "offset_y": "m",
}
#: Width of the weak prior at the config value: rolling radius relative, the others
#: absolute (scale, rad, m). Twenty times or more the resolutions below.
PRIOR_WIDTH = {
    "rolling_radius": 0.25,
    "scale": 0.05,
    "rotation": 0.1,
    "offset_x": 0.01,
    "offset_y": 0.01,
}
#: A parameter is identified when its standard error is below this: the rolling radius
#: relative (1 %), the scale absolute (0.2 %), the rotation in rad (5 mrad), the offset
#: in m (0.5 mm).
RESOLUTION = {
    "rolling_radius": 0.01,
    "scale": 0.002,
    "rotation": 0.005,
    "offset_x": 5e-4,
    "offset_y": 5e-4,
}
#: Estimates correlated beyond this (in absolute value) are reported as confounded.
CONFOUNDED_CORRELATION = 0.98
#: A parameter belongs to a confounded combination when its component in the
#: combination's eigenvector is at least this fraction of the largest.
GROUP_WEIGHT = 0.2
#: Residuals beyond this many robust sigmas are outliers (lost ball, bad detection).
OUTLIER_SIGMAS = 5.0
#: Fewest usable camera frames for a fit.
MIN_FRAMES = 20
#: Newton iterations for the nearest contact angle of each frame.
NEWTON_ITER = 30
_NAMES = {
    "rolling_radius": "rolling radius",
    "scale": "camera scale",
    "rotation": "camera rotation",
    "offset_x": "camera offset x",
    "offset_y": "camera offset y",
}


@dataclass(frozen=True)
class GeometrySettings:
    """What the geometry fit frees and how it weighs the frames.

    Parameters
    ----------
    target : {"radius", "gap"}, default "radius"
        Report the rolling radius as the ball radius at the configured half gap, or as
        the half gap at the configured ball radius.
    fit_radius : bool, default True
        Fit the rolling radius (False: keep the config's and fit the camera only).
    camera : sequence of str, default ("scale", "rotation")
        The camera's pose parameters to fit (:data:`CAMERA_PARAMETERS`); the others
        stay exact (scale 1, rotation 0, offset 0). The offset is not fitted by
        default: on a rolling run the ball stays above the axle (within the VHC's
        ``c`` of the top), so an offset along the world's y and the rolling radius
        move it the same way (correlation 0.999 on a synthetic run); a camera whose
        origin is calibrated on the axle needs no offset.
    latency : float or None
        Camera latency (s): capture time = arrival minus this. ``None``: the config's
        ``[loop] camera_latency_s`` (0 if absent).
    noise : float or None
        Camera noise (m, std) for the robust loss's scale and the prior's weight.
        ``None``: the config's ``[loop] camera_noise_m``, else 0.5 mm.
    bootstrap : int, default 0
        Moving-block bootstrap resamples (0: the linearized errors only).
    block : float, default 1.0
        Length of a bootstrap block (s of camera frames).
    seed : int, default 0
        Seed of the bootstrap.
    """

    target: str = "radius"
    fit_radius: bool = True
    camera: tuple[str, ...] = ("scale", "rotation")
    latency: float | None = None
    noise: float | None = None
    bootstrap: int = 0
    block: float = 1.0
    seed: int = 0

    def __post_init__(self) -> None:
        if self.target not in GEOMETRY_TARGETS:
            raise ValueError(
                f"`target` must be one of {', '.join(GEOMETRY_TARGETS)}, got {self.target!r}"
            )
        cam = tuple(self.camera)
        unknown = [c for c in cam if c not in CAMERA_PARAMETERS]
        if unknown:
            raise ValueError(
                f"`camera`: unknown {unknown}; choose from {', '.join(CAMERA_PARAMETERS)}"
            )
        object.__setattr__(self, "camera", cam)
        if not self.fit_radius and not cam:
            raise ValueError("nothing to fit: set `fit_radius` or name `camera` parameters")
        if self.latency is not None and not (math.isfinite(self.latency) and self.latency >= 0):
            raise ValueError(f"`latency` must be >= 0 (s), got {self.latency!r}")
        if self.noise is not None and not (math.isfinite(self.noise) and self.noise > 0):
            raise ValueError(f"`noise` must be > 0 (m), got {self.noise!r}")
        if int(self.bootstrap) != self.bootstrap or self.bootstrap < 0:
            raise ValueError(f"`bootstrap` must be a whole number >= 0, got {self.bootstrap!r}")
        if not (math.isfinite(self.block) and self.block > 0):
            raise ValueError(f"`block` must be > 0 (s), got {self.block!r}")

    @property
    def free(self) -> tuple[str, ...]:
        """Fitted parameters in the internal order."""
        return tuple(
            n for n in _ALL if (n == "rolling_radius" and self.fit_radius) or n in self.camera
        )


@dataclass(frozen=True)
class GeometryEstimate:
    """One fitted quantity.

    Attributes
    ----------
    name, unit : str
    config_value : float
        The value the config (or an exact camera) gives.
    value : float
        The estimate.
    stderr : float
        Its standard error (the larger of linearized and bootstrap).
    identified : bool
        Standard error below the resolution, physical, and not only the prior.
    reason : str
        Why not identified ("" when it is).
    """

    name: str
    unit: str
    config_value: float
    value: float
    stderr: float
    identified: bool
    reason: str = ""

    def to_dict(self) -> dict[str, Any]:
        return {
            "unit": self.unit,
            "config": self.config_value,
            "value": self.value,
            "stderr": self.stderr,
            "interval_95": [self.value - 1.96 * self.stderr, self.value + 1.96 * self.stderr],
            "identified": self.identified,
            "reason": self.reason,
        }


@dataclass(frozen=True, eq=False)
class GeometryResult:
    """The geometry fit.

    Attributes
    ----------
    target : str
        ``"radius"`` or ``"gap"`` (:data:`GEOMETRY_TARGETS`).
    estimates : dict of GeometryEstimate
        The fitted parameters (``rolling_radius`` in m, ``scale``, ``rotation`` rad,
        ``offset_x``, ``offset_y`` m), plus ``ball_radius`` or ``half_gap`` (m), the
        rolling radius as the config states it.
    correlation : ndarray, shape (P, P)
        Correlation of the fitted parameters (order ``free``).
    free : tuple of str
    confounded : list of dict
        Combinations the frames see while they do not see their parts (small
        eigenvalues of the correlation; a pair correlated beyond
        :data:`CONFOUNDED_CORRELATION`): ``parameters``, ``weights`` (the
        eigenvector), ``eigenvalue``, ``correlation`` (for a pair) and a sentence.
    seen_distance : dict
        The ball centre's distance from the camera's origin at the frames' median
        contact angle ``phi`` (rad): ``model`` (the config's geometry, exact camera),
        ``fitted`` and its ``stderr`` (m), ``difference`` (m).
    alternatives : dict of GeometryEstimate
        When the rolling radius and the scale are both free and not both identified:
        each fitted alone, everything else exact (``rolling_radius_alone``,
        ``scale_alone``).
    frames, outliers : int
        Camera frames used, and those beyond :data:`OUTLIER_SIGMAS`.
    residual_rms : dict
        Inliers' orthogonal distance rms (m) at the config (``before``) and fitted
        (``after``).
    span : dict
        What the frames cover: ``theta`` and ``phi`` ranges (rad).
    notes : tuple of str
    """

    target: str
    estimates: dict[str, GeometryEstimate]
    correlation: FloatArray
    free: tuple[str, ...]
    confounded: list[dict[str, Any]]
    seen_distance: dict[str, float]
    alternatives: dict[str, GeometryEstimate]
    frames: int
    outliers: int
    residual_rms: dict[str, float]
    span: dict[str, float]
    notes: tuple[str, ...] = ()
    _config_ball: tuple[float, float] = field(default=(math.nan, math.nan), repr=False)

    @property
    def identified(self) -> bool:
        """The rolling radius is identified (what ``--export`` writes)."""
        e = self.estimates.get("rolling_radius")
        return bool(e is not None and e.identified)

    def describe(self) -> list[str]:
        """Plain lines for a human: a header, one line per estimate (config, fitted,
        standard error, whether identified), the confounded combinations, the distance
        the camera sees, the one-at-a-time alternatives and the notes."""
        rms = self.residual_rms
        lines = [
            f"geometry ({self.frames} camera frames, {self.outliers} outliers; residual rms "
            f"{rms['before'] * 1e3:.3f} -> {rms['after'] * 1e3:.3f} mm; "
            "camera = scale Rot(rotation) world + offset):"
        ]
        for name, e in self.estimates.items():
            state = "identified" if e.identified else f"not identified: {e.reason}"
            lines.append(
                f"  {name:<16} {e.config_value:>12.6g} {e.value:>12.6g} {e.stderr:>11.2g}  "
                f"{e.unit}  ({state})"
            )
        lines += [f"  confounded: {c['note']}" for c in self.confounded]
        d = self.seen_distance
        lines.append(
            f"  ball centre from the axle at phi = {d['phi_rad']:.3f} rad: model "
            f"{d['model'] * 1e3:.3f} mm, camera {d['fitted'] * 1e3:.3f} +- "
            f"{d['stderr'] * 1e3:.3f} mm ({d['difference'] * 1e3:+.3f} mm)"
        )
        for name, e in self.alternatives.items():
            lines.append(
                f"  {name}: {e.value:.6g} +- {e.stderr:.2g} {e.unit} (config "
                f"{e.config_value:.6g}, {(e.value / e.config_value - 1) * 100:+.2f} %; "
                "everything else exact)"
            )
        lines += [f"  note: {note}" for note in self.notes]
        return lines

    def summary(self) -> dict[str, Any]:
        return {
            "target": self.target,
            "estimates": {k: e.to_dict() for k, e in self.estimates.items()},
            "correlation": {
                "parameters": list(self.free),
                "matrix": [[float(v) for v in row] for row in self.correlation],
            },
            "confounded": self.confounded,
            "seen_distance_m": self.seen_distance,
            "alternatives": {k: e.to_dict() for k, e in self.alternatives.items()},
            "frames": self.frames,
            "outliers": self.outliers,
            "residual_rms_m": self.residual_rms,
            "span_rad": self.span,
            "camera_model": "camera = scale Rot(rotation) world + (offset_x, offset_y)",
            "notes": list(self.notes),
        }

    def config(self, base: Any) -> Any:
        """``base`` (a RobotConfig) with the fitted geometry: ``[ball] radius`` or
        ``[ball] half_gap`` when the rolling radius is identified, unchanged otherwise.

        The camera's pose has no config key; it is reported only. A ball inertia the
        config computed as a thin shell is computed again for the new radius.
        """
        from butterfly_robot.config import RobotConfig
        from butterfly_robot.model.parameters import thin_shell_inertia

        if not self.identified:
            return base
        doc = base.to_dict()
        key = "ball_radius" if self.target == "radius" else "half_gap"
        value = self.estimates[key].value
        if self.target == "radius":
            doc["ball"]["radius"] = value
            if base.params.ball.inertia_from_shell:
                doc["ball"]["inertia"] = thin_shell_inertia(doc["ball"]["mass"], value)
        else:
            doc["ball"]["half_gap"] = value
        return RobotConfig.from_dict(doc)


# -- the contour, vectorized ---------------------------------------------------------------
class _Contour:
    """``delta_vec, tau, n, kappa_f, |delta_vec'|`` of a shape at many contact angles."""

    def __init__(self, shape: Any) -> None:
        phi = ca.SX.sym("phi")
        delta = shape.delta(phi)
        if not isinstance(delta, ca.SX):
            delta = ca.SX(delta)
        d1 = ca.jacobian(delta, phi)
        xi = ca.vertcat(ca.sin(phi), ca.cos(phi))
        e = ca.vertcat(ca.cos(phi), -ca.sin(phi))
        length = ca.sqrt(delta**2 + d1**2)
        tau = (d1 * xi + delta * e) / length
        normal = ca.vertcat(-tau[1], tau[0])
        kappa = -ca.dot(ca.jacobian(tau, phi), normal) / length
        self._f = ca.Function("contour", [phi], [delta * xi, tau, normal, kappa, length])

    def __call__(self, phi: FloatArray) -> tuple[FloatArray, ...]:
        out = self._f(phi.reshape(1, -1))
        dv, tau, nrm = (np.asarray(out[k]).T for k in range(3))
        return dv, tau, nrm, np.asarray(out[3]).ravel(), np.asarray(out[4]).ravel()


def _nearest_phi(contour: _Contour, p: FloatArray, phi0: FloatArray) -> FloatArray:
    """Contact angle of the point of the ball-centre curve nearest to each ``p`` (body
    frame, shape (N, 2)): ``tau(phi) . (p - delta_vec(phi)) = 0``, by Newton from
    ``phi0``."""
    phi = phi0.copy()
    active = np.arange(len(phi))
    for _ in range(NEWTON_ITER):
        dv, tau, nrm, kappa, length = contour(phi[active])
        rel = p[active] - dv
        f = np.sum(tau * rel, axis=1)
        d = np.sum(nrm * rel, axis=1)
        fp = -length * (1.0 + kappa * d)
        # Far from the curve (a lost ball) the slope can vanish: step by the arc instead.
        fp = np.where(np.abs(fp) > 0.1 * length, fp, -length)
        step = np.clip(-f / fp, -0.3, 0.3)
        phi[active] += step
        active = active[np.abs(step) > 1e-12]
        if len(active) == 0:
            break
    return phi


def camera_positions(run: RecordedRun, latency: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The camera frames of ``run`` usable for the geometry: ``(t_capture, theta, xy)``.

    ``xy`` (shape (N, 2), m) excludes NaN and ``x = y = 0`` (the loop's "no ball");
    ``theta`` (rad) is the encoder interpolated at the capture time (the log's own,
    else arrival minus ``latency``).
    """
    x, y = run.camera_x, run.camera_y
    ok = np.isfinite(x) & np.isfinite(y) & ~((x == 0) & (y == 0))
    tc = np.where(np.isfinite(run.camera_t_capture), run.camera_t_capture, run.t - latency)[ok]
    theta = np.interp(tc, run.t, run.theta)
    return tc, theta, np.column_stack([x[ok], y[ok]])


def _rot(angle: FloatArray | float) -> FloatArray:
    c, s = np.cos(angle), np.sin(angle)
    return (
        np.array([[c, -s], [s, c]])
        if np.ndim(angle) == 0
        else np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)
    )


class _Problem:
    """Residuals and Jacobian of the orthogonal distances for a set of frames."""

    def __init__(
        self,
        contour: _Contour,
        theta: FloatArray,
        xy: FloatArray,
        nominal: FloatArray,
        free: Sequence[int],
        noise: float,
        phi0: FloatArray,
    ) -> None:
        self.contour = contour
        self.theta = theta
        self.xy = xy
        self.nominal = nominal
        self.free = list(free)
        self.noise = noise
        self.phi = phi0.copy()
        widths = [PRIOR_WIDTH[n] * (nominal[0] if n == "rolling_radius" else 1.0) for n in _ALL]
        self.width = np.array(widths)

    def full(self, x: FloatArray) -> FloatArray:
        out = self.nominal.copy()
        out[self.free] = x
        return out

    def body(self, q: FloatArray) -> FloatArray:
        _, s, a, ox, oy = q
        w = (self.xy - np.array([ox, oy])) @ _rot(a)  # rows: Rot(-a) (c - o)
        c, sn = np.cos(self.theta), np.sin(self.theta)
        # Pi(-theta) w
        return np.column_stack([c * w[:, 0] + sn * w[:, 1], -sn * w[:, 0] + c * w[:, 1]]) / s

    def distances(self, q: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        p = self.body(q)
        self.phi = _nearest_phi(self.contour, p, self.phi)
        dv, _, nrm, _, _ = self.contour(self.phi)
        return p, dv, nrm, np.sum(nrm * (p - dv), axis=1)

    def residuals(self, x: FloatArray) -> FloatArray:
        q = self.full(x)
        _, _, _, d = self.distances(q)
        r = q[1] * (d - q[0])
        prior = self.noise * (x - self.nominal[self.free]) / self.width[self.free]
        return np.concatenate([r, prior])

    def data_jacobian(self, q: FloatArray) -> FloatArray:
        """d r / d (R, s, a, x0, y0), shape (N, 5), at the current nearest angles."""
        p, _, nrm, d = self.distances(q)
        R, s, a, _, _ = q
        jp = np.column_stack([-p[:, 1], p[:, 0]])  # J p, J = [[0, -1], [1, 0]]
        m = -(self.theta + a)  # Pi(-theta) Rot(-a) = Rot(m)
        cm, sm = np.cos(m), np.sin(m)
        # (Rot(m)^T n)_k
        mt_n = np.column_stack([cm * nrm[:, 0] + sm * nrm[:, 1], -sm * nrm[:, 0] + cm * nrm[:, 1]])
        return np.column_stack(
            [
                np.full(len(d), -s),
                (d - R) - np.sum(nrm * p, axis=1),
                -s * np.sum(nrm * jp, axis=1),
                -mt_n[:, 0],
                -mt_n[:, 1],
            ]
        )

    def jacobian(self, x: FloatArray) -> FloatArray:
        j = self.data_jacobian(self.full(x))[:, self.free]
        prior = np.diag(self.noise / self.width[self.free])
        return np.vstack([j, prior])


def _solve(prob: _Problem, x0: FloatArray, f_scale: float) -> FloatArray:
    from scipy.optimize import least_squares

    sol = least_squares(
        prob.residuals,
        x0,
        jac=prob.jacobian,
        loss="soft_l1",
        f_scale=f_scale,
        x_scale=prob.width[prob.free] * 0.01,
        xtol=1e-12,
        ftol=1e-12,
        gtol=1e-12,
        max_nfev=200,
    )
    if not np.all(np.isfinite(sol.x)):
        raise ConvergenceError("the geometry fit did not converge (non-finite parameters)")
    return np.asarray(sol.x, dtype=float)


def _covariance(prob: _Problem, q: FloatArray) -> tuple[FloatArray, NDArray[np.bool_], float]:
    """Linearized covariance of the free parameters from the inliers, the inlier mask
    and the inliers' rms (m)."""
    _, _, _, d = prob.distances(q)
    r = q[1] * (d - q[0])
    sigma = 1.4826 * float(np.median(np.abs(r - np.median(r))))
    sigma = max(sigma, 1e-9)
    inl = np.abs(r) <= OUTLIER_SIGMAS * sigma
    j = prob.data_jacobian(q)[inl][:, prob.free]
    rms = float(np.sqrt(np.mean(r[inl] ** 2)))
    n, k = int(inl.sum()), len(prob.free)
    s2 = float(np.sum(r[inl] ** 2)) / max(n - k, 1)
    info = j.T @ j / s2 + np.diag(1.0 / prob.width[prob.free] ** 2)
    return np.linalg.inv(info), inl, rms


def _bootstrap_std(
    prob: _Problem,
    q: FloatArray,
    inliers: NDArray[np.bool_],
    blocks: Sequence[NDArray[np.int_]],
    draws: int,
    seed: int,
) -> FloatArray:
    """Standard deviation of the free parameters over block resamples of the frames.

    Each resample takes as many blocks as there are, drawn with replacement, and moves
    the fit by one Gauss-Newton step from the full fit (the residuals are linear in
    the parameters to well within their errors there), so that hundreds of resamples
    cost one Jacobian.
    """
    _, _, _, d = prob.distances(q)
    r = q[1] * (d - q[0])
    jac = prob.data_jacobian(q)[:, prob.free]
    x = q[prob.free]
    pw = prob.noise / prob.width[prob.free]
    pr = pw * (x - prob.nominal[prob.free])
    rng = np.random.default_rng(seed)
    kept = [b[inliers[b]] for b in blocks]
    # Per block: J^T J and J^T r, so that a resample is a sum of small matrices.
    jtj = np.array([jac[b].T @ jac[b] for b in kept])
    jtr = np.array([jac[b].T @ r[b] for b in kept])
    out = np.empty((draws, len(x)))
    for i in range(draws):
        pick = rng.integers(0, len(kept), len(kept))
        a = jtj[pick].sum(axis=0) + np.diag(pw**2)
        g = jtr[pick].sum(axis=0) + pw * pr
        out[i] = x - np.linalg.solve(a, g)
    return np.asarray(np.std(out, axis=0, ddof=1), dtype=float)


def _confounded(corr: FloatArray, names: Sequence[str]) -> list[dict[str, Any]]:
    """The combinations the frames see while they do not see their parts.

    A small eigenvalue ``lambda`` of the correlation matrix is a combination of the
    standardized parameters known far better than each of them: for two parameters
    of correlation ``c`` it is ``1 - |c|``. Each eigenvalue below
    ``1 - CONFOUNDED_CORRELATION`` is reported with the parameters that carry its
    eigenvector (components above :data:`GROUP_WEIGHT`).
    """
    out: list[dict[str, Any]] = []
    if len(names) < 2:
        return out
    lam, vec = np.linalg.eigh(corr)
    for k in np.argsort(lam):
        if lam[k] >= 1 - CONFOUNDED_CORRELATION:
            break
        v = vec[:, k] / np.max(np.abs(vec[:, k]))
        members = [i for i in range(len(names)) if abs(v[i]) >= GROUP_WEIGHT]
        params = [names[i] for i in members]
        label = ", ".join(_NAMES[p] for p in params)
        entry: dict[str, Any] = {
            "parameters": params,
            "weights": [float(v[i]) for i in members],
            "eigenvalue": float(lam[k]),
            "correlation": float(corr[members[0], members[1]]) if len(members) == 2 else None,
        }
        if len(members) == 2:
            entry["note"] = (
                f"{label.replace(', ', ' and ')}: correlation {corr[members[0], members[1]]:.3f}; "
                "the frames see only a combination of them"
            )
        else:
            entry["note"] = (
                f"{label}: the frames see only a combination of them (eigenvalue "
                f"{lam[k]:.2g} of their correlation)"
            )
        out.append(entry)
    return out


def _config_ball(cfg: Any) -> tuple[float, float]:
    b = cfg.params.ball
    return float(b.radius), float(b.half_gap)


def fit_geometry(
    runs: RecordedRun | Sequence[RecordedRun],
    config: Any,
    settings: GeometrySettings | None = None,
) -> GeometryResult:
    """Fit the rolling radius and the camera's pose to the ball-centre positions.

    Parameters
    ----------
    runs : RecordedRun or sequence of RecordedRun
        Logs with camera frames (frame-only logs contribute nothing and are skipped).
    config : RobotConfig
        The robot (its contour, ball radius, half gap; ``[loop]`` latency and noise).
    settings : GeometrySettings, optional

    Returns
    -------
    GeometryResult

    Raises
    ------
    ValueError
        Fewer than :data:`MIN_FRAMES` usable camera frames.
    ConvergenceError
        The least-squares fit did not converge.
    """
    s = settings if settings is not None else GeometrySettings()
    run_list = [runs] if isinstance(runs, RecordedRun) else list(runs)
    loop = dict(getattr(config, "loop", {}) or {})
    latency = s.latency if s.latency is not None else float(loop.get("camera_latency_s", 0.0))
    noise = s.noise if s.noise is not None else float(loop.get("camera_noise_m", 0.5e-3) or 0.5e-3)
    parts = [camera_positions(r, latency) for r in run_list]
    run_of = np.concatenate([np.full(len(p[0]), i) for i, p in enumerate(parts)])
    tc = np.concatenate([p[0] for p in parts])
    theta = np.concatenate([p[1] for p in parts])
    xy = np.concatenate([p[2] for p in parts]).reshape(-1, 2)
    if len(tc) < MIN_FRAMES:
        raise ValueError(
            f"the geometry fit needs at least {MIN_FRAMES} camera frames with the ball "
            f"(x, y not both 0); the logs have {len(tc)}: give a log that has the ball "
            "(a rolling run or the ball on a still frame), or --geometry none"
        )
    from butterfly_robot.model.geometry import Geometry

    params = config.params
    r_b, r_f = _config_ball(config)
    r0 = params.rolling_radius
    geom = Geometry(params.shape, r0)
    contour = _Contour(params.shape)
    nominal = np.array([r0, 1.0, 0.0, 0.0, 0.0])
    free_names = s.free
    free = [_ALL.index(n) for n in free_names]
    # Start: the observed polar angle is the ball centre's varphi.
    c, sn = np.cos(theta), np.sin(theta)
    pb = np.column_stack([c * xy[:, 0] + sn * xy[:, 1], -sn * xy[:, 0] + c * xy[:, 1]])
    phi0 = geom.phi_from_varphi(np.arctan2(pb[:, 0], pb[:, 1]))
    prob = _Problem(contour, theta, xy, nominal, free, noise, phi0)
    f_scale = 3.0 * noise
    _, _, _, d_before = prob.distances(nominal)
    r_before = d_before - r0
    x = _solve(prob, nominal[free], f_scale)
    q = prob.full(x)
    cov, inl, rms_after = _covariance(prob, q)
    sig_before = 1.4826 * float(np.median(np.abs(r_before - np.median(r_before))))
    inl_b = np.abs(r_before) <= OUTLIER_SIGMAS * max(sig_before, 1e-9)
    rms_before = float(np.sqrt(np.mean(r_before[inl_b] ** 2)))
    phi_fit = prob.phi.copy()
    se = np.sqrt(np.diag(cov))
    notes: list[str] = []

    # Moving-block bootstrap over the frames (per log, blocks of `block` seconds).
    blocks: list[NDArray[np.int_]] = []
    if s.bootstrap > 0:
        order = np.lexsort((tc, run_of))
        for i in range(len(parts)):
            idx = order[run_of[order] == i]
            if len(idx) == 0:
                continue
            edges = np.floor((tc[idx] - tc[idx][0]) / s.block).astype(int)
            blocks.extend(idx[edges == e] for e in np.unique(edges))
        se = np.maximum(se, _bootstrap_std(prob, q, inl, blocks, s.bootstrap, s.seed))
        notes.append(
            f"standard errors: the larger of linearized and {s.bootstrap} resamples of "
            f"{len(blocks)} blocks of {s.block:g} s"
        )
    corr_cov = cov * np.outer(se / np.sqrt(np.diag(cov)), se / np.sqrt(np.diag(cov)))
    dsd = np.sqrt(np.diag(corr_cov))
    corr = corr_cov / np.outer(dsd, dsd)

    confounded = _confounded(corr, free_names)
    estimates: dict[str, GeometryEstimate] = {}
    for k, name in enumerate(free_names):
        val = float(x[k])
        ref = nominal[_ALL.index(name)]
        bound = RESOLUTION[name] * (r0 if name == "rolling_radius" else 1.0)
        partners = sorted(
            {_NAMES[p] for g in confounded if name in g["parameters"] for p in g["parameters"]}
            - {_NAMES[name]}
        )
        reason = ""
        if partners:
            reason = f"confounded with {', '.join(partners)}: only a combination is seen"
        elif not se[k] <= bound:
            reason = (
                f"standard error {se[k]:.3g} {_UNITS[name]} above the resolution "
                f"{bound:.3g} {_UNITS[name]}"
            )
        elif name in ("rolling_radius", "scale") and not val > 0:
            reason = "not positive"
        estimates[name] = GeometryEstimate(
            name, _UNITS[name], float(ref), val, float(se[k]), not reason, reason
        )

    if "rolling_radius" in estimates:
        e = estimates["rolling_radius"]
        if s.target == "radius":
            rb = math.sqrt(e.value**2 + r_f**2)
            estimates["ball_radius"] = GeometryEstimate(
                "ball_radius", "m", r_b, rb, e.stderr * e.value / rb, e.identified, e.reason
            )
        else:
            ok = e.value < r_b
            rf = math.sqrt(r_b**2 - e.value**2) if ok else math.nan
            reason = e.reason or ("" if ok else "rolling radius above the ball radius")
            estimates["half_gap"] = GeometryEstimate(
                "half_gap",
                "m",
                r_f,
                rf,
                e.stderr * e.value / rf if ok else math.inf,
                e.identified and ok,
                reason,
            )
            if not ok:
                estimates["rolling_radius"] = replace(e, identified=False, reason=reason)

    # What the data see: the ball centre's distance from the camera's origin at the
    # median contact angle (at the median frame angle).
    phi_med = float(np.median(np.mod(phi_fit[inl] + np.pi, 2 * np.pi) - np.pi))
    th_med = float(np.median(theta[inl]))

    def seen(qv: FloatArray) -> float:
        g = Geometry(params.shape, float(qv[0]), validate=False)
        w = _rot(th_med) @ g.ball_centre(phi_med)
        cam = qv[1] * (_rot(float(qv[2])) @ w) + qv[3:5]
        return float(np.hypot(cam[0], cam[1]))

    d_model = float(np.hypot(*geom.ball_centre(phi_med)))
    d_fit = seen(q)
    grad = np.zeros(len(free))
    for k, ix in enumerate(free):
        h = 1e-6 * max(abs(q[ix]), 1e-3)
        qp, qm = q.copy(), q.copy()
        qp[ix] += h
        qm[ix] -= h
        grad[k] = (seen(qp) - seen(qm)) / (2 * h)
    d_se = float(np.sqrt(grad @ corr_cov @ grad))
    seen_distance = {
        "phi_rad": phi_med,
        "theta_rad": th_med,
        "model": d_model,
        "fitted": d_fit,
        "stderr": d_se,
        "difference": d_fit - d_model,
    }

    alternatives: dict[str, GeometryEstimate] = {}
    er, es = estimates.get("rolling_radius"), estimates.get("scale")
    if er is not None and es is not None and not (er.identified and es.identified):
        for name in ("rolling_radius", "scale"):
            k = _ALL.index(name)
            ap = _Problem(contour, theta, xy, nominal, [k], noise, phi_fit)
            xa = _solve(ap, nominal[[k]], f_scale)
            qa = ap.full(xa)
            ca_, inl_a, _ = _covariance(ap, qa)
            sa = float(np.sqrt(ca_[0, 0]))
            if blocks:
                sa = max(sa, float(_bootstrap_std(ap, qa, inl_a, blocks, s.bootstrap, s.seed)[0]))
            bound = RESOLUTION[name] * (r0 if name == "rolling_radius" else 1.0)
            alternatives[f"{name}_alone"] = GeometryEstimate(
                f"{name}_alone",
                _UNITS[name],
                float(nominal[k]),
                float(xa[0]),
                sa,
                sa <= bound,
                "" if sa <= bound else f"standard error above {bound:.3g}",
            )
        notes.append(
            "rolling radius and camera scale are not both identified: each is also given "
            "fitted alone, the other exact (alternatives)"
        )
    span = {
        "theta_min": float(np.min(theta[inl])),
        "theta_max": float(np.max(theta[inl])),
        "phi_min": float(np.min(phi_fit[inl])),
        "phi_max": float(np.max(phi_fit[inl])),
    }
    if span["theta_max"] - span["theta_min"] < 2 * np.pi:
        notes.append(
            "the frame turned less than one revolution: the camera's offset and rotation "
            "are seen only in one orientation"
        )
    return GeometryResult(
        target=s.target,
        estimates=estimates,
        correlation=corr,
        free=free_names,
        confounded=confounded,
        seen_distance=seen_distance,
        alternatives=alternatives,
        frames=int(inl.sum()),
        outliers=int((~inl).sum()),
        residual_rms={"before": rms_before, "after": rms_after},
        span=span,
        notes=tuple(notes),
        _config_ball=(r_b, r_f),
    )
