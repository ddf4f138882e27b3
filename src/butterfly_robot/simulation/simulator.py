"""Simulation of the full robot (4 states) and of the reduced dynamics.

The full model is integrated in the internal state ``xi = (theta, phi, theta_dot,
varphi_dot)``, in which every term is explicit (no inversion of ``g`` per step and no
look-up table), with angles never wrapped. Events are located by the integrator's
root finding on its dense output:

* ``contact_lost``: ``F_n`` crosses zero downwards;
* ``slipped``: ``mu F_n - |F_s|`` crosses zero downwards (only if ``mu`` is given);
* ``torque_limit``: ``|u|`` reaches the limit (only if given);
* ``singular``: ``alpha(varphi)`` of the VHC crosses zero (only with a VHC);
* ``vhc_error_0p1_rad``: ``|theta - Theta(varphi)|`` first reaches 0.1 rad (a flag,
  the run goes on).

A non-finite state or a solver failure ends the run with status ``failed``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.integrate import solve_ivp

from butterfly_robot._checks import real, run_switches
from butterfly_robot._version import __version__
from butterfly_robot.compiled import fall_back_to_interpreted, use_compiled
from butterfly_robot.errors import CompilerError, ConvergenceError, VHCError
from butterfly_robot.model.robot import Robot
from butterfly_robot.planning.reduced import IntegralOfMotion, ReducedDynamics, on_constraint
from butterfly_robot.simulation.controllers import Controller, compiled_torque
from butterfly_robot.simulation.results import Event, SimulationResult

# on_constraint lives in planning.reduced (the state on a VHC); the simulation room, where
# the package first exposed it, keeps the name.
__all__ = ["SimulationOptions", "on_constraint", "simulate", "simulate_reduced"]

FloatArray = NDArray[np.float64]

#: Threshold of the VHC-error flag (rad).
VHC_ERROR_FLAG = 0.1
#: Seconds of wall time between two progress reports.
PROGRESS_INTERVAL_S = 0.5
#: Allowed integrator tolerances: below 1e-13 the steps reach rounding; above 1e-3 the
#: run is not a solution of the model in any useful sense.
RTOL_MIN, RTOL_MAX = 1e-13, 1e-3
#: Largest number of stored samples of one run (``duration / sample_dt``).
MAX_SAMPLES = 1e6
#: The ``solve_ivp`` methods accepted (explicit ones suit this non-stiff model).
METHODS = ("DOP853", "RK45", "RK23", "Radau", "BDF", "LSODA")


@dataclass(frozen=True)
class SimulationOptions:
    """How to run a simulation.

    Parameters
    ----------
    duration : float
        Simulated time (s).
    rtol, atol : float
        Integrator tolerances, in ``[1e-13, 1e-3]``.
    method : str
        A ``scipy.integrate.solve_ivp`` method (explicit ones suit this non-stiff model).
    sample_dt : float
        Spacing of the stored samples (s); the end of the run is always stored.
    check_contact : bool
        End the run when ``F_n`` reaches zero.
    mu : float or None
        Friction coefficient for the slip check; ``None``: no slip check.
    torque_limit : float or None
        End the run when ``|u|`` reaches it (N m); ``None``: no limit.
    progress : callable or None
        Called as ``progress(t, duration)`` at most every 0.5 s of wall time.
    compiled : bool or None
        Run in compiled C (needs a C compiler; the first use compiles, later ones load
        from the cache). ``None`` (default): if a C compiler is found. With
        ``method="DOP853"`` and a controller that has ``torque_function()`` (all of
        this package's), the whole run is one call into a C port of SciPy's DOP853
        with the same steps, dense output and event location (the native simulator,
        :mod:`butterfly_robot.simulation._native`); otherwise SciPy integrates with
        the model compiled. The route is recorded in ``metadata["solver"]["route"]``.
    """

    duration: float = 5.0
    rtol: float = 1e-9
    atol: float = 1e-9
    method: str = "DOP853"
    sample_dt: float = 0.01
    check_contact: bool = True
    mu: float | None = None
    torque_limit: float | None = None
    progress: Callable[[float, float], None] | None = None
    compiled: bool | None = None

    def __post_init__(self) -> None:
        def num(key: str, **kw: Any) -> float:
            v = real(key, getattr(self, key), error=ValueError, **kw)
            object.__setattr__(self, key, v)
            return v

        object.__setattr__(
            self,
            "duration",
            real(
                "duration",
                self.duration,
                "s",
                lo=0.0,
                lo_open=True,
                error=ValueError,
                label="`duration` (--duration)",
            ),
        )
        num("sample_dt", lo=0.0, lo_open=True)
        num("rtol", lo=RTOL_MIN, hi=RTOL_MAX)
        num("atol", lo=RTOL_MIN, hi=RTOL_MAX)
        if self.duration / self.sample_dt > MAX_SAMPLES:
            raise ValueError(
                f"`duration` (--duration) = {self.duration:g} s stores "
                f"{self.duration / self.sample_dt:.3g} samples (one every `sample_dt` = "
                f"{self.sample_dt:g} s), more than {MAX_SAMPLES:g} (MAX_SAMPLES); shorten the "
                f"run to at most {MAX_SAMPLES * self.sample_dt:g} s or raise `sample_dt`"
            )
        if self.method not in METHODS:
            raise ValueError(
                f"`method` must be one of {', '.join(METHODS)} (scipy.integrate.solve_ivp), "
                f"got {self.method!r}"
            )
        if self.mu is not None:
            num("mu", lo=0.0)
        if self.torque_limit is not None:
            num("torque_limit", lo=0.0, lo_open=True)
        run_switches(self)

    def describe(self) -> dict[str, Any]:
        d = asdict(self)
        d.pop("progress")
        return d


class _NonFinite(Exception):
    pass


class _Model:
    """The functions the integration loop evaluates, in CasADi's virtual machine or
    compiled to C (``compiled=True``; see :mod:`butterfly_robot.compiled`)."""

    def __init__(self, robot: Robot, reduced: ReducedDynamics | None, compiled: bool) -> None:
        d = robot.dynamics
        self.dynamics = d
        self.compiled = compiled
        # Built once per model: the compiled versions are memoized per function object.
        self.f_rhs = d.f_xi_dot
        self.f_forces = d.f_forces
        self.reduced = reduced
        p = reduced.parameter_values if reduced is not None else np.zeros(0)
        if reduced is not None:
            self.f_alpha = reduced.f_alpha
        if compiled:
            from butterfly_robot.compiled import compile_function

            c_rhs = compile_function(self.f_rhs)
            c_forces = compile_function(self.f_forces)
            self.rhs = lambda xi, u: c_rhs.first(xi, u).copy()
            self.forces = lambda xi, u: tuple(float(v[0]) for v in c_forces(xi, u)[:2])
            if reduced is not None:
                c_alpha = compile_function(self.f_alpha)
                c_err = compile_function(reduced.f_vhc_error)
                self.alpha = lambda phi: float(c_alpha.first(phi, p)[0])
                self.vhc_error = lambda xi: float(c_err.first(xi, p)[0])
        else:
            self.rhs = lambda xi, u: np.asarray(self.f_rhs(xi, u)).ravel()
            self.forces = lambda xi, u: tuple(float(v) for v in self.f_forces(xi, u)[:2])
            if reduced is not None:
                self.alpha = lambda phi: float(self.f_alpha(phi, p))
                self.vhc_error = lambda xi: float(reduced.f_vhc_error(xi, p))


def _torque_fn(
    controller: Controller, model: _Model, compiled: bool = False
) -> Callable[[float, FloatArray], float]:
    if compiled and callable(getattr(controller, "torque_function", None)):
        return compiled_torque(controller)
    internal = getattr(controller, "torque_internal", None)
    if callable(internal):
        return lambda t, xi: float(internal(t, xi))
    geo = model.dynamics.geometry

    def via_public(t: float, xi: FloatArray) -> float:
        x = np.array([xi[0], float(geo.g(xi[1])), xi[2], xi[3]])
        return float(controller(t, x))

    return via_public


def simulate(
    robot: Robot,
    controller: Controller,
    x0: ArrayLike,
    options: SimulationOptions | None = None,
    *,
    reduced: ReducedDynamics | None = None,
    launch: tuple[float, float] | None = None,
) -> SimulationResult:
    """Simulate the full robot under ``controller`` from the public state ``x0``.

    Parameters
    ----------
    robot : Robot
    controller : Controller
        ``u = controller(t, x)`` (N m).
    x0 : array_like, shape (4,)
        ``(theta, varphi, theta_dot, varphi_dot)`` at t = 0.
    options : SimulationOptions, optional
    reduced : ReducedDynamics, optional
        The VHC the run is measured against (VHC error, singular event, integral of motion).
    launch : (varphi0, varphi_dot0), optional
        Reference of the integral of motion; defaults to ``x0``'s ``varphi`` and rate.

    Returns
    -------
    SimulationResult
        Never raises for a physical end of the run (contact lost, slip, ...): the
        status says what happened. Raises ``ValueError`` for bad arguments.
    """
    opts = options if options is not None else SimulationOptions()
    x0 = np.asarray(x0, dtype=float)
    if x0.shape != (4,) or not np.all(np.isfinite(x0)):
        raise ValueError(
            f"`x0` must be 4 finite numbers (theta, varphi, theta_dot, varphi_dot), got {x0!r}"
        )
    if not callable(controller):
        raise ValueError(f"`controller` must be callable as controller(t, x), got {controller!r}")
    compiled = use_compiled(opts.compiled)
    try:
        if (
            compiled
            and opts.method == "DOP853"
            and callable(getattr(controller, "torque_function", None))
        ):
            return _simulate_native(robot, controller, x0, opts, reduced, launch)
        model = _Model(robot, reduced, compiled)
        torque = _torque_fn(controller, model, compiled)
    except CompilerError as exc:
        if opts.compiled is not None:
            raise
        fall_back_to_interpreted(exc)
        compiled = False
        model = _Model(robot, reduced, compiled)
        torque = _torque_fn(controller, model, compiled)
    xi0 = model.dynamics.to_internal(x0)
    counter = [0]
    last_report = [time.perf_counter()]

    def rhs(t: float, xi: FloatArray) -> FloatArray:
        counter[0] += 1
        u = torque(t, xi)
        out = model.rhs(xi, u)
        if not (math.isfinite(u) and np.all(np.isfinite(out))):
            raise _NonFinite(t)
        if opts.progress is not None:
            now = time.perf_counter()
            if now - last_report[0] > PROGRESS_INTERVAL_S:
                last_report[0] = now
                opts.progress(t, opts.duration)
        return out

    def forces(t: float, xi: FloatArray) -> tuple[float, float]:
        fn, fs = model.forces(xi, torque(t, xi))
        return fn, fs

    mu = opts.mu if opts.mu is not None else 0.0
    lim = opts.torque_limit if opts.torque_limit is not None else math.inf

    def slip(t: float, xi: FloatArray) -> float:
        fn, fs = forces(t, xi)
        return mu * fn - abs(fs)

    functions: dict[str, Callable[[float, FloatArray], float]] = {
        "contact_lost": lambda t, xi: forces(t, xi)[0],
        "slipped": slip,
        "torque_limit": lambda t, xi: lim - abs(torque(t, xi)),
        "singular": lambda t, xi: model.alpha(xi[1]),
        "vhc_error_0p1_rad": lambda t, xi: VHC_ERROR_FLAG**2 - model.vhc_error(xi) ** 2,
    }
    watched = _events(opts, reduced)
    kinds = list(watched)
    events = []
    for kind, terminal in watched.items():
        fn = functions[kind]
        fn.terminal = terminal  # type: ignore[attr-defined]
        fn.direction = -1  # type: ignore[attr-defined]
        events.append(fn)

    t_eval = np.append(np.arange(0.0, opts.duration, opts.sample_dt), opts.duration)
    start = time.perf_counter()
    status, message = "completed", f"ran the full {opts.duration:g} s"
    found: list[Event] = []
    fn0, fs0 = forces(0.0, xi0)
    initial_fail = _initial_failure(fn0, fs0, opts)
    if initial_fail is not None:
        ts, ys = np.zeros(1), xi0[:, None]
        status, message = initial_fail
        found.append(Event(status, 0.0, tuple(float(v) for v in x0)))
    else:
        try:
            sol = solve_ivp(
                rhs,
                (0.0, opts.duration),
                xi0,
                method=opts.method,
                rtol=opts.rtol,
                atol=opts.atol,
                t_eval=t_eval,
                events=events or None,
            )
            ts, ys = sol.t, sol.y
            if sol.status == -1:
                status, message = "failed", f"integrator failed: {sol.message}"
            for kind, te, ye in zip(kinds, sol.t_events or [], sol.y_events or [], strict=False):
                for tk, yk in zip(te, ye, strict=True):
                    state = tuple(float(v) for v in model.dynamics.to_public(yk))
                    found.append(Event(kind, float(tk), state))
            found.sort(key=lambda e: e.t)
            if sol.status == 1:
                term = next(e for e in found if e.kind != "vhc_error_0p1_rad")
                status = term.kind
                message = _terminal_message(term, opts)
                yk = np.asarray(sol.y_events[kinds.index(term.kind)][0])
                ts = np.append(ts, term.t)
                ys = np.concatenate([ys, yk[:, None]], axis=1)
        except _NonFinite as exc:
            status, message = "failed", f"the state became non-finite at t = {exc.args[0]:.6g} s"
            ts, ys = np.zeros(1), xi0[:, None]
    wall = time.perf_counter() - start
    run = _Run(robot, controller, opts, reduced, _launch(x0, launch))
    return _assemble(run, model, torque, ts, ys.T, status, message, tuple(found), counter[0], wall)


@dataclass(frozen=True)
class _Run:
    """What a run was asked to do (for assembling its result)."""

    robot: Robot
    controller: Controller
    opts: SimulationOptions
    reduced: ReducedDynamics | None
    launch: tuple[float, float]


def _launch(x0: FloatArray, launch: tuple[float, float] | None) -> tuple[float, float]:
    return launch if launch is not None else (float(x0[1]), float(x0[3]))


def _events(opts: SimulationOptions, reduced: ReducedDynamics | None) -> dict[str, bool]:
    """The events a run watches for, each with whether it ends the run (both routes)."""
    events: dict[str, bool] = {}
    if opts.check_contact:
        events["contact_lost"] = True
    if opts.mu is not None:
        events["slipped"] = True
    if opts.torque_limit is not None:
        events["torque_limit"] = True
    if reduced is not None:
        events["singular"] = True
        events["vhc_error_0p1_rad"] = False
    return events


def _terminal_message(event: Event, opts: SimulationOptions) -> str:
    return {
        "contact_lost": "the ball left the frame (F_n reached 0)",
        "slipped": f"the ball slipped (|F_s| reached mu F_n, mu = {opts.mu})",
        "torque_limit": f"|u| reached the torque limit {opts.torque_limit} N m",
        "singular": "alpha of the VHC reached 0: the reduced dynamics are singular",
    }[event.kind] + f" at t = {event.t:.9g} s"


def _initial_failure(fn0: float, fs0: float, opts: SimulationOptions) -> tuple[str, str] | None:
    if opts.check_contact and fn0 <= 0:
        return (
            "contact_lost",
            f"F_n = {fn0:.3g} N <= 0 at the start: the ball is not pressed on the frame",
        )
    if opts.mu is not None and abs(fs0) > opts.mu * fn0:
        return ("slipped", f"|F_s| > mu F_n at the start (|F_s| = {abs(fs0):.3g} N)")
    return None


def _simulate_native(
    robot: Robot,
    controller: Controller,
    x0: FloatArray,
    opts: SimulationOptions,
    reduced: ReducedDynamics | None,
    launch: tuple[float, float] | None,
) -> SimulationResult:
    """:func:`simulate` as one call into compiled C (see :mod:`._native`)."""
    from butterfly_robot.simulation._native import native_simulator

    f_u, pc = controller.torque_function()  # type: ignore[attr-defined]
    sim = native_simulator(robot.dynamics, f_u, reduced)
    pr = reduced.parameter_values if reduced is not None else None
    xi0 = robot.dynamics.to_internal(x0)
    start = time.perf_counter()
    series0 = sim.series(xi0, pc=pc, pr=pr)
    fail = _initial_failure(
        float(series0["normal_force"][0]), float(series0["friction_force"][0]), opts
    )
    found: list[Event] = []
    nfev = 0
    if fail is not None:
        status, message = fail
        ts, xis = np.zeros(1), xi0[None, :]
        found.append(Event(status, 0.0, tuple(float(v) for v in x0)))
    else:
        last = [start]

        def progress(t: float) -> bool:
            now = time.perf_counter()
            if opts.progress is not None and now - last[0] > PROGRESS_INTERVAL_S:
                last[0] = now
                opts.progress(t, opts.duration)
            return False

        t_eval = np.append(np.arange(0.0, opts.duration, opts.sample_dt), opts.duration)
        out = sim.integrate(
            xi0,
            opts.duration,
            t_eval,
            pc=pc,
            pr=pr,
            rtol=opts.rtol,
            atol=opts.atol,
            events=_events(opts, reduced),
            mu=opts.mu if opts.mu is not None else 0.0,
            torque_limit=opts.torque_limit if opts.torque_limit is not None else math.inf,
            vhc_error_flag=VHC_ERROR_FLAG,
            progress=progress if opts.progress is not None else None,
        )
        nfev = out.nfev
        ts, xis = out.t, out.xi
        for kind, tk, yk in out.events:
            found.append(Event(kind, tk, tuple(float(v) for v in robot.dynamics.to_public(yk))))
        status, message = "completed", f"ran the full {opts.duration:g} s"
        if out.status == 1:
            term = next(e for e in found if e.kind != "vhc_error_0p1_rad")
            status, message = term.kind, _terminal_message(term, opts)
            ts = np.append(ts, out.t_end)
            xis = np.concatenate([xis, out.xi_end[None, :]])
        elif out.status != 0:
            status = "failed"
            message = f"integrator failed at t = {out.t_end:.6g} s: {out.message}"
            if ts.size == 0:  # failed on the first step: keep the initial state
                ts, xis = np.zeros(1), xi0[None, :]
        if out.events_found > len(out.events):
            message += f" ({out.events_found - len(out.events)} later events not stored)"
    series = sim.series(xis, pc=pc, pr=pr)
    wall = time.perf_counter() - start
    run = _Run(robot, controller, opts, reduced, _launch(x0, launch))
    return _result(run, ts, xis, series, status, message, tuple(found), nfev, wall, "native DOP853")


def _assemble(
    run: _Run,
    model: _Model,
    torque: Callable[[float, FloatArray], float],
    t: FloatArray,
    xi: FloatArray,
    status: str,
    message: str,
    events: tuple[Event, ...],
    nfev: int,
    wall: float,
) -> SimulationResult:
    u = np.array([torque(float(tk), xk) for tk, xk in zip(t, xi, strict=True)])
    fn, fs, energy, varphi = (np.asarray(o).ravel() for o in model.f_forces(xi.T, u.reshape(1, -1)))
    rd = run.reduced
    vhc_err = (
        np.asarray(rd.f_vhc_error(xi.T, rd.parameter_values)).ravel()
        if rd is not None
        else np.full(len(t), np.nan)
    )
    series = {
        "u": u,
        "normal_force": fn,
        "friction_force": fs,
        "energy": energy,
        "varphi": varphi,
        "vhc_error": vhc_err,
    }
    route = f"scipy {run.opts.method}" + (" (compiled model)" if model.compiled else "")
    return _result(run, t, xi, series, status, message, events, nfev, wall, route)


def _result(
    run: _Run,
    t: FloatArray,
    xi: FloatArray,
    series: dict[str, FloatArray],
    status: str,
    message: str,
    events: tuple[Event, ...],
    nfev: int,
    wall: float,
    route: str,
) -> SimulationResult:
    reduced, controller, opts = run.reduced, run.controller, run.opts
    launch = run.launch
    states = xi.copy()
    states[:, 1] = series["varphi"]
    if reduced is not None:
        try:
            iom: IntegralOfMotion | None = reduced.integral_of_motion(*launch)
        except (ConvergenceError, VHCError):  # alpha vanishes: no integral of motion
            iom = None
        iom_err = (
            iom(states[:, 1], states[:, 3], xi[:, 1])
            if iom is not None
            else np.full(len(t), np.nan)
        )
    else:
        iom_err = np.full(len(t), np.nan)
    describe = getattr(controller, "describe", None)
    meta = {
        "package_version": __version__,
        "parameters": _params_dict(run.robot),
        "controller": describe()
        if callable(describe)
        else {"name": getattr(controller, "name", "custom")},
        "solver": {**opts.describe(), "route": route},
        "launch": {"varphi_rad": launch[0], "varphi_dot_rad_s": launch[1]},
    }
    return SimulationResult(
        status=status,
        message=message,
        t=np.asarray(t, dtype=float),
        states=states,
        u=series["u"],
        normal_force=series["normal_force"],
        friction_force=series["friction_force"],
        energy=series["energy"],
        vhc_error=series["vhc_error"] if reduced is not None else np.full(len(t), np.nan),
        iom_error=iom_err,
        events=events,
        rhs_evaluations=nfev,
        wall_time=wall,
        metadata=meta,
    )


def _params_dict(robot: Robot) -> dict[str, Any]:
    return robot.params.to_dict(strict=False)


def simulate_reduced(
    reduced: ReducedDynamics,
    varphi0: float,
    varphi_dot0: float,
    duration: float,
    rtol: float = 1e-12,
    t_eval: ArrayLike | None = None,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Integrate ``alpha varphi_dd + beta varphi_dot^2 + gamma = 0``.

    Returns
    -------
    t, varphi, varphi_dot : ndarray, shape (N,)
    """
    geo = reduced.dynamics.geometry
    p = reduced.parameter_values
    sol = solve_ivp(
        lambda t, y: np.asarray(reduced.f_reduced_rhs(y[0], y[1], p)).ravel(),
        (0.0, duration),
        [float(geo.phi_from_varphi(varphi0)), varphi_dot0],
        method="DOP853",
        rtol=rtol,
        atol=rtol,
        t_eval=None if t_eval is None else np.asarray(t_eval, dtype=float),
    )
    if not sol.success:
        raise RuntimeError(f"reduced dynamics integration failed: {sol.message}")
    return sol.t, geo.g(sol.y[0]), sol.y[1]
