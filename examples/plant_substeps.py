"""How many substeps the realistic loop's plant (RK4) and its observer (Kutta's
third-order method) need.

Runs the recommended motion of the default robot in the realistic loop for 20 s
(+5 % mismatch on ball mass, frame inertia and ball radius, 2 mN m axle friction),
then, at every 10th control period of that run, takes one period from the stored
state with the torque the controller held, in 1, 2 and 4 substeps, against 32
substeps of RK4. It prints the largest local error per period of each state; for the
plant, what 20 000 periods would add up to if every error had the same sign; for the
observer, the error as an acceleration (error / period), next to the acceleration
uncertainty its filter assumes (the filter corrects its estimate with every reading, so
its integration errors do not add up over a run; they act like a model error). The
plant uses ``PLANT_SUBSTEPS`` of ``butterfly_robot.simulation.closed_loop``, the
observer's prediction ``FILTER_SUBSTEPS`` of ``butterfly_robot.control.observer``.

    python examples/plant_substeps.py
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from butterfly_robot.compiled import compile_function
from butterfly_robot.config import load_config
from butterfly_robot.control import stabilizer_from_config
from butterfly_robot.control.observer import rk3_step_function, rk4_step_function
from butterfly_robot.loop import SIGMA_ACC, SIGMA_ACC_CALIBRATED, Mismatch, loop_options
from butterfly_robot.simulation import on_constraint
from butterfly_robot.simulation._plant import plant_functions
from butterfly_robot.simulation.closed_loop import FRICTION_SMOOTHING, simulate_closed_loop

CONFIG = Path(__file__).with_name("recommended_defaults.toml")
SUBSTEPS = (1, 2, 4)
REFERENCE = 32
EVERY = 10


def main(duration: float = 20.0, every: int = EVERY) -> dict[str, dict[int, np.ndarray]]:
    """Largest local error per period, ``{"plant" | "observer": {substeps: (4,)}}``."""
    cfg = load_config(CONFIG)
    stab = stabilizer_from_config(cfg, control_rate=1000.0)
    x0 = on_constraint(stab.reduced, cfg.launch.varphi, cfg.launch.varphi_dot)
    mm = Mismatch(0.05, 0.05, 0.05)
    opts = loop_options(
        cfg.loop,
        realistic=True,
        duration=duration,
        mu=0.6,
        mismatch=mm,
        sample_dt=1e-3,
        record_measurements=True,
    )
    res = simulate_closed_loop(stab.robot, stab.controller, x0, opts)
    torque = res.measurements.torque
    h = 1.0 / opts.control_rate
    rp = stab.robot.params
    nominal = stab.robot.dynamics
    print(f"run: {res.status}, {len(torque)} periods of {h * 1e3:g} ms")

    def plant_step(n: int):
        pf = plant_functions(rp.shape, rp.gravity, h, n, FRICTION_SMOOTHING)
        return pf, compile_function(pf.step)

    pf_ref, ref = plant_step(REFERENCE)
    p = pf_ref.parameters(mm.parameters(rp), opts.coulomb, opts.coulomb_backward, opts.viscous)
    plant = {n: plant_step(n)[1] for n in SUBSTEPS}
    filt = {n: compile_function(rk3_step_function(nominal, h, n)) for n in SUBSTEPS}
    filt_ref = compile_function(rk4_step_function(nominal, h, REFERENCE))
    err_plant = {n: np.zeros(4) for n in SUBSTEPS}
    err_filter = {n: np.zeros(4) for n in SUBSTEPS}
    for i in range(0, len(torque), every):
        u = float(torque[i])
        xi = pf_ref.internal_state(res.states[i], p, nominal.geometry)
        want = ref(xi, u, p)[0]
        xi_n = nominal.to_internal(res.states[i])
        want_f = filt_ref(xi_n, u)[0]
        for n in SUBSTEPS:
            err_plant[n] = np.maximum(err_plant[n], np.abs(plant[n](xi, u, p)[0] - want))
            err_filter[n] = np.maximum(err_filter[n], np.abs(filt[n](xi_n, u)[0] - want_f))
    names = "theta (rad), phi (rad), theta_dot (rad/s), varphi_dot (rad/s)"
    print(f"largest error of one period against {REFERENCE} substeps of RK4: {names}")
    for n in SUBSTEPS:
        e = err_plant[n]
        print(
            f"  plant (RK4)      {n} substep(s): "
            + ", ".join(f"{v:.2g}" for v in e)
            + f"; 20 000 periods at most {20_000 * e[3]:.2g} rad/s on varphi_dot"
        )
    for n in SUBSTEPS:
        e = err_filter[n]
        print(
            f"  observer (RK3)   {n} substep(s): "
            + ", ".join(f"{v:.2g}" for v in e)
            + f"; as an acceleration {e[3] / h:.2g} rad/s^2 on varphi"
        )
    print(
        f"the observer's acceleration uncertainty: {SIGMA_ACC:g} rad/s^2 (default), "
        f"{SIGMA_ACC_CALIBRATED:g} rad/s^2 (calibrated model); per period "
        f"{SIGMA_ACC_CALIBRATED * math.sqrt(h):.2g} rad/s (std)"
    )
    return {"plant": err_plant, "observer": err_filter}


if __name__ == "__main__":
    main()
