"""The native simulator: model, controller, events and integrator in one compiled library.

The closed-loop right-hand side ``xi_dot = f(xi, u(xi))``, the event functions and
the stored series are generated as C by CasADi and compiled, together with
``dop853.c`` (a port of SciPy's DOP853 with dense output and event location), into
one shared library (see :mod:`butterfly_robot.compiled` for the cache). A whole run
is one call into C: nothing goes through Python per step.

Library inputs, in this order for every generated function: the internal state
``xi`` (4), the controller's parameters ``pc``, the VHC's parameters ``pr`` and the
event parameters ``q = (mu, torque_limit, vhc_error_flag)``.
"""

from __future__ import annotations

import ctypes
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from butterfly_robot._memo import Memo
from butterfly_robot.compiled import build_library, generate_c, load_library
from butterfly_robot.model.dynamics import Dynamics
from butterfly_robot.planning.reduced import ReducedDynamics

__all__ = ["EVENT_KINDS", "NativeOutcome", "NativeSimulator", "native_simulator"]

FloatArray = NDArray[np.float64]

#: Event functions of the library, in its order (``g`` falls through zero at the event).
EVENT_KINDS = ("contact_lost", "slipped", "torque_limit", "singular", "vhc_error_0p1_rad")
#: Series of ``bfr_outputs``, in its order.
OUTPUT_NAMES = ("u", "normal_force", "friction_force", "energy", "varphi", "vhc_error")
#: Status codes of ``bfr_integrate``.
STATUS = {
    0: "done",
    1: "terminal event",
    -1: "the step size fell below 10 ulp of t",
    -2: "the state became non-finite",
    -3: "aborted by the progress callback",
    -4: "out of memory",
    -5: "a model function failed",
}
#: Events stored per run; more are counted, not stored.
EVENT_CAPACITY = 4096
#: Integrator steps between two progress callbacks.
PROGRESS_EVERY = 2000

_SOURCE = Path(__file__).parent / "c" / "dop853.c"
_PROGRESS = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_double)


def _coefficients_header() -> bytes:
    """The DOP853 tableau as C arrays, written from SciPy's own coefficients."""
    from scipy.integrate._ivp import dop853_coefficients as dc

    def arr(name: str, a: Any) -> str:
        a = np.asarray(a, dtype=float)
        if a.ndim == 1:
            body = ", ".join(repr(float(v)) for v in a)
            return f"static const double {name}[{a.shape[0]}] = {{{body}}};\n"
        rows = ",\n    ".join("{" + ", ".join(repr(float(v)) for v in r) + "}" for r in a)
        return f"static const double {name}[{a.shape[0]}][{a.shape[1]}] = {{\n    {rows}}};\n"

    n_stages = int(dc.N_STAGES)
    text = (
        "/* Written from scipy.integrate._ivp.dop853_coefficients. */\n"
        f"#define BFR_N_STAGES {n_stages}\n"
        f"#define BFR_N_STAGES_EXTENDED {int(dc.N_STAGES_EXTENDED)}\n"
        f"#define BFR_INTERPOLATOR_POWER {int(dc.INTERPOLATOR_POWER)}\n"
        + arr("BFR_A", dc.A)
        + arr("BFR_B", dc.B)
        + arr("BFR_C", dc.C)
        + arr("BFR_E3", dc.E3)
        + arr("BFR_E5", dc.E5)
        + arr("BFR_D", dc.D)
    )
    return text.encode()


def _model_functions(
    dynamics: Dynamics, torque: ca.Function, reduced: ReducedDynamics | None
) -> list[ca.Function]:
    xi = ca.MX.sym("xi", 4)
    pc = ca.MX.sym("pc", torque.nnz_in(1))
    pr = ca.MX.sym("pr", reduced.parameter_values.size if reduced is not None else 0)
    q = ca.MX.sym("q", 3)
    if torque.n_in() != 2 or torque.numel_out(0) != 1:
        raise ValueError(
            f"`torque` must be u = f(xi, p) with one scalar output, got {torque.name()!r}: "
            f"{torque.n_in()} inputs, output of size {torque.numel_out(0)}"
        )
    u = ca.densify(torque(xi, pc))  # a structural zero (u = 0) must still fill its slot
    xi_dot = dynamics.f_xi_dot(xi, u)
    fn, fs, energy, varphi = dynamics.f_forces(xi, u)[:4]
    if reduced is not None:
        alpha = reduced.f_alpha(xi[1], pr)
        err = reduced.f_vhc_error(xi, pr)
    else:
        alpha, err = ca.MX(1.0), ca.MX(0.0)
    g = ca.densify(
        ca.vertcat(fn, q[0] * fn - ca.fabs(fs), q[1] - ca.fabs(u), alpha, q[2] ** 2 - err**2)
    )
    out = ca.densify(ca.vertcat(u, fn, fs, energy, varphi, err))
    args = [xi, pc, pr, q]
    return [
        ca.Function("bfr_rhs", args, [xi_dot]),
        ca.Function("bfr_events", args, [g]),
        ca.Function("bfr_outputs", args, [out]),
    ]


@dataclass(frozen=True)
class NativeOutcome:
    """What one native run returns.

    Attributes
    ----------
    status : int
        A key of :data:`STATUS` (0: reached the end; 1: a terminal event).
    t : ndarray, shape (N,)
        The sample times reached.
    xi : ndarray, shape (N, 4)
        Internal states at ``t``.
    events : tuple of (kind, t, xi)
        Located events in time order, ``xi`` of shape (4,).
    events_found : int
        All events found (more than ``len(events)`` if the capacity was exceeded).
    nfev, steps : int
        Right-hand-side evaluations and accepted steps.
    t_end : float
        Where the run stopped (the event time for a terminal event).
    xi_end : ndarray, shape (4,)
    """

    status: int
    t: FloatArray
    xi: FloatArray
    events: tuple[tuple[str, float, FloatArray], ...]
    events_found: int
    nfev: int
    steps: int
    t_end: float
    xi_end: FloatArray

    @property
    def message(self) -> str:
        return STATUS.get(self.status, f"unknown status {self.status}")


class NativeSimulator:
    """One compiled closed loop: ``dynamics`` under ``torque(xi, pc)``, measured against
    ``reduced`` (or no VHC).

    Build it through :func:`native_simulator`, which keeps one per model and process.
    """

    def __init__(
        self, dynamics: Dynamics, torque: ca.Function, reduced: ReducedDynamics | None
    ) -> None:
        functions = _model_functions(dynamics, torque, reduced)
        sources = {
            "bfr_model.c": generate_c("bfr_model", functions),
            "dop853.c": _SOURCE.read_bytes(),
            "bfr_dop853_coefficients.h": _coefficients_header(),
        }
        self.path = build_library("bfr_native", sources)
        self.n_pc = functions[0].nnz_in(1)
        self.n_pr = functions[0].nnz_in(2)
        lib = load_library(self.path)
        dp = ctypes.POINTER(ctypes.c_double)
        lp = ctypes.POINTER(ctypes.c_long)
        ip = ctypes.POINTER(ctypes.c_int)
        d, lg = ctypes.c_double, ctypes.c_long
        lib.bfr_integrate.restype = ctypes.c_int
        lib.bfr_integrate.argtypes = [
            dp, dp, dp, ip, d, d, dp, d, d, d, dp, lg, dp, lp, dp, dp, ip, lg, lp, lp, lp,
            dp, dp, _PROGRESS, lg,
        ]  # fmt: skip
        lib.bfr_series.restype = ctypes.c_int
        lib.bfr_series.argtypes = [dp, dp, dp, dp, lg, dp]
        lib.bfr_rhs_loop.restype = ctypes.c_int
        lib.bfr_rhs_loop.argtypes = [dp, dp, dp, lg, dp]
        self._lib = lib

    def _params(self, pc: ArrayLike, pr: ArrayLike | None) -> tuple[FloatArray, FloatArray]:
        pc_a = np.asarray(pc, dtype=float).ravel()
        pr_a = np.zeros(self.n_pr) if pr is None else np.asarray(pr, dtype=float).ravel()
        if pc_a.size != self.n_pc:
            raise ValueError(f"`pc` must have {self.n_pc} values, got {pc_a.size}")
        if pr_a.size != self.n_pr:
            raise ValueError(f"`pr` must have {self.n_pr} values, got {pr_a.size}")
        # Empty parameter vectors still get a valid buffer to point at.
        return np.append(pc_a, 0.0), np.append(pr_a, 0.0)

    def integrate(
        self,
        xi0: ArrayLike,
        duration: float,
        t_eval: ArrayLike,
        *,
        pc: ArrayLike,
        pr: ArrayLike | None = None,
        rtol: float = 1e-9,
        atol: float = 1e-9,
        events: dict[str, bool] | None = None,
        mu: float = 0.0,
        torque_limit: float = math.inf,
        vhc_error_flag: float = 0.1,
        progress: Any = None,
    ) -> NativeOutcome:
        """Integrate from ``xi0`` at t = 0 to ``duration`` (s).

        ``events`` maps kinds of :data:`EVENT_KINDS` to ``terminal``; absent kinds are
        off. ``progress(t)`` is called every few thousand steps; a true return aborts.
        """
        pc_a, pr_a = self._params(pc, pr)
        y0 = np.ascontiguousarray(xi0, dtype=float).ravel()
        if y0.shape != (4,):
            raise ValueError(f"`xi0` must have 4 values, got {y0.size}")
        te = np.ascontiguousarray(t_eval, dtype=float).ravel()
        if te.size and (np.any(np.diff(te) < 0) or te[0] < 0 or te[-1] > duration):
            raise ValueError("`t_eval` must be ascending and within [0, duration]")
        modes = np.zeros(len(EVENT_KINDS), dtype=np.intc)
        for kind, terminal in (events or {}).items():
            if kind not in EVENT_KINDS:
                raise ValueError(f"unknown event {kind!r}; choose from {EVENT_KINDS}")
            modes[EVENT_KINDS.index(kind)] = 2 if terminal else 1
        q = np.array([mu, torque_limit, vhc_error_flag], dtype=float)
        y_eval = np.zeros((te.size, 4))
        ev_t = np.zeros(EVENT_CAPACITY)
        ev_y = np.zeros((EVENT_CAPACITY, 4))
        ev_k = np.zeros(EVENT_CAPACITY, dtype=np.intc)
        n_done, n_ev, nfev, steps = (ctypes.c_long() for _ in range(4))
        t_end = ctypes.c_double()
        y_end = np.zeros(4)

        def ptr(a: NDArray[Any], kind: Any = ctypes.c_double) -> Any:
            return a.ctypes.data_as(ctypes.POINTER(kind))

        # The callback always runs (every PROGRESS_EVERY steps): it is where Python sees a
        # pending Ctrl-C during a long C run. An exception raised in it (KeyboardInterrupt
        # included) cannot cross C, so it aborts the run and is raised again below.
        raised: list[BaseException] = []

        def on_progress(t: float) -> int:
            try:
                return int(bool(progress(t))) if progress is not None else 0
            except BaseException as exc:
                raised.append(exc)
                return 1

        cb = _PROGRESS(on_progress)
        status = self._lib.bfr_integrate(
            ptr(pc_a), ptr(pr_a), ptr(q), ptr(modes, ctypes.c_int), 0.0, float(duration),
            ptr(y0), float(rtol), float(atol), math.inf, ptr(te), te.size, ptr(y_eval),
            ctypes.byref(n_done), ptr(ev_t), ptr(ev_y), ptr(ev_k, ctypes.c_int), EVENT_CAPACITY,
            ctypes.byref(n_ev), ctypes.byref(nfev), ctypes.byref(steps), ctypes.byref(t_end),
            ptr(y_end), cb, PROGRESS_EVERY,
        )  # fmt: skip
        if raised:
            raise raised[0]
        n = n_done.value
        stored = min(n_ev.value, EVENT_CAPACITY)
        found = tuple(
            (EVENT_KINDS[int(ev_k[i])], float(ev_t[i]), ev_y[i].copy()) for i in range(stored)
        )
        return NativeOutcome(
            status=int(status),
            t=te[:n].copy(),
            xi=y_eval[:n],
            events=tuple(sorted(found, key=lambda e: e[1])),
            events_found=n_ev.value,
            nfev=nfev.value,
            steps=steps.value,
            t_end=t_end.value,
            xi_end=y_end,
        )

    def rhs_loop(
        self, xi: ArrayLike, n: int, *, pc: ArrayLike, pr: ArrayLike | None = None
    ) -> FloatArray:
        """Evaluate the closed-loop right-hand side ``n`` times at ``xi`` inside C (the
        benchmark's cost per call without Python); returns ``xi_dot``."""
        pc_a, pr_a = self._params(pc, pr)
        x = np.ascontiguousarray(xi, dtype=float).ravel()
        out = np.zeros(4)
        dp = ctypes.POINTER(ctypes.c_double)
        rc = self._lib.bfr_rhs_loop(
            pc_a.ctypes.data_as(dp), pr_a.ctypes.data_as(dp), x.ctypes.data_as(dp), n,
            out.ctypes.data_as(dp),
        )  # fmt: skip
        if rc != 0:
            raise RuntimeError(f"bfr_rhs_loop failed: {STATUS.get(rc, rc)}")
        return out

    def series(
        self, xi: ArrayLike, *, pc: ArrayLike, pr: ArrayLike | None = None
    ) -> dict[str, FloatArray]:
        """The stored series (:data:`OUTPUT_NAMES`) at internal states ``(N, 4)``."""
        pc_a, pr_a = self._params(pc, pr)
        xs = np.ascontiguousarray(xi, dtype=float).reshape(-1, 4)
        out = np.zeros((xs.shape[0], len(OUTPUT_NAMES)))
        q = np.zeros(3)
        dp = ctypes.POINTER(ctypes.c_double)
        rc = self._lib.bfr_series(
            pc_a.ctypes.data_as(dp),
            pr_a.ctypes.data_as(dp),
            q.ctypes.data_as(dp),
            xs.ctypes.data_as(dp),
            xs.shape[0],
            out.ctypes.data_as(dp),
        )
        if rc != 0:
            raise RuntimeError(f"bfr_series failed: {STATUS.get(rc, rc)}")
        return {name: out[:, i].copy() for i, name in enumerate(OUTPUT_NAMES)}


# One library per (model, controller, VHC) and process: generating the C source to find
# the cache entry costs a fraction of a second; a run costs milliseconds. The memo keeps
# the newest few (a design study builds many VHCs).
MEMO_SIZE = 16
_MEMO: Memo[NativeSimulator] = Memo(MEMO_SIZE, by_value=False)


def native_simulator(
    dynamics: Dynamics, torque: ca.Function, reduced: ReducedDynamics | None
) -> NativeSimulator:
    """The native simulator of this model, controller function and VHC (memoized)."""
    key = (
        dynamics.f_xi_dot,
        dynamics.f_forces,
        torque,
        None if reduced is None else reduced.f_alpha,
        None if reduced is None else reduced.f_vhc_error,
    )
    return _MEMO.get(key, lambda: NativeSimulator(dynamics, torque, reduced))
