"""``reproduce``: run the study and write the report folder.

The folder holds ``index.html`` (self-contained: images and data embedded, no
network), ``figures/*.png`` and ``*.svg``, ``summary.json`` with every number on the
page, ``orbit.csv`` and the runs (``runs/*.csv|npz|json``). It is written into a fresh
sibling folder and renamed into place when complete.
"""

from __future__ import annotations

import base64
import html
import io
import time
from collections.abc import Callable, Collection
from concurrent.futures import Executor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np

from butterfly_robot._background import Background
from butterfly_robot._interrupt import check as check_interrupt
from butterfly_robot._version import __version__
from butterfly_robot.config import RobotConfig, save_config
from butterfly_robot.io import atomic_write_json, atomic_write_text, to_jsonable, write_folder
from butterfly_robot.report.animation import animation_data, player_html
from butterfly_robot.report.figures import FIGURES, NEEDS_RECOMMENDED
from butterfly_robot.report.study import Study, run_study

__all__ = ["ReproduceResult", "configured_motion_note", "reproduce", "summary_of"]

#: Seconds of the recommended motion's realistic run in the report's animation.
ANIMATION_S = 20.0


def draw_figures(
    study: Study, names: Collection[str] | None = None
) -> dict[str, tuple[bytes, bytes]]:
    """The figures ``names`` (default: all) of
    :data:`~butterfly_robot.report.figures.FIGURES` as ``(svg, png)`` bytes, by name."""
    out = {}
    for name, fn in FIGURES.items():
        if names is not None and name not in names:
            continue
        check_interrupt()
        fig = fn(study)
        svg = io.BytesIO()
        fig.savefig(svg, format="svg")
        # The layout is the SVG's: not computed again for the PNG.
        fig.set_layout_engine("none")
        png = io.BytesIO()
        fig.savefig(png, format="png", dpi=110)
        plt.close(fig)
        out[name] = (svg.getvalue(), png.getvalue())
    return out


@dataclass(frozen=True)
class ReproduceResult:
    """Where the report went and what it says."""

    out: Path
    summary: dict[str, Any]
    wall_time: float


def _run_summary(r: Any) -> dict[str, Any] | None:
    if r is None:
        return None
    s = r.summary()
    s.pop("events", None)
    s.pop("wall_time_s", None)
    return s


def summary_of(study: Study) -> dict[str, Any]:
    """Every number shown on the page, as a JSON-ready dictionary."""
    g = study.circle_general
    closed = study.circle_closed_form_states
    fe = study.feasibility
    out: dict[str, Any] = {
        "package_version": __version__,
        "quick": study.quick,
        "config": study.config.to_dict(),
        "geometry": study.geometry_summary,
        "assumption": {
            "max_angle_difference_deg": float(np.degrees(np.max(np.abs(study.assumption_angle)))),
            "max_position_difference_m": float(np.max(study.assumption_position)),
        },
        "validation": {
            "circle_general_vs_closed_form_max_abs_rad": float(np.max(np.abs(g.states - closed))),
            "energy_drift_exact_max_rel": float(np.max(np.abs(study.energy_exact))),
            "energy_drift_thesis_coriolis_max_rel": float(np.max(np.abs(study.energy_thesis))),
            "energy_duration_s": float(study.energy_t[-1]),
        },
        "feasibility": fe.to_dict(),
        "admissible_c": study.interval.to_dict() if study.interval is not None else None,
        "orbit": study.orbit.summary() if study.orbit is not None else None,
        "open_loop": _run_summary(study.open_loop),
        "stabilize": study.stabilizer.design.summary() if study.stabilizer is not None else None,
        "stabilized": _run_summary(study.stabilized),
        "realistic": _run_summary(study.realistic),
        "robustness": study.robustness.summary() if study.robustness is not None else None,
        "recommended": _recommended_summary(study),
        "timings_s": study.timings,
    }
    out["thesis_vs_package"] = _thesis_table(study, out)
    return to_jsonable(out)


def _recommended_summary(study: Study) -> dict[str, Any] | None:
    rec = study.recommended
    if rec is None:
        return None
    out: dict[str, Any] = {"design": rec.design.to_dict(), "found": rec.found}
    if rec.config is not None:
        out["config"] = rec.config.to_dict()
        out["orbit"] = study.recommended_orbit.summary() if study.recommended_orbit else None
        stab = study.recommended_stabilizer
        out["stabilize"] = stab.design.summary() if stab is not None else None
        out["realistic"] = _run_summary(study.recommended_realistic)
        rob = study.recommended_robustness
        out["robustness"] = rob.summary() if rob is not None else None
    out["candidates"] = rec.selection.to_dict() if rec.selection is not None else None
    return out


def _hold_text(hf: dict[str, Any] | None) -> str:
    """``k99 (k50)`` with the parts of k99, from a summary's ``hold_factor``."""
    if not hf:
        return "n/a"

    def num(v: float | None) -> str:
        return "inf" if v is None else f"{v:.3g}"

    parts = ", ".join(f"{k} {num(v)}" for k, v in hf["p99_over_tolerance"].items())
    return f"{num(hf['k99'])} ({num(hf['k50'])}); p99 over tolerance: {parts}"


def _side_by_side(s: dict[str, Any]) -> list[tuple[str, Any, Any]]:
    """Rows ``(quantity, configured motion, recommended motion)`` of the report."""
    rec = s.get("recommended") or {}
    rc = rec.get("config") or {}

    def motion(cfg: dict[str, Any]) -> str:
        v = cfg.get("vhc") or {}
        params = ", ".join(f"{k} = {val:.4g}" for k, val in v.items() if isinstance(val, float))
        return f"{v.get('family', 'n/a')} ({params})" if v else "n/a"

    def launch(cfg: dict[str, Any]) -> Any:
        return (cfg.get("launch") or {}).get("varphi_dot")

    def held(r: dict[str, Any] | None) -> str:
        if not r:
            return "n/a"
        spec = r["spec"]
        verdicts = ", ".join(f"{k} {v}" for k, v in r["verdicts"].items())
        return (
            f"{r['success_rate']:.0%} of {r['runs']} runs of {spec['duration']:g} s held "
            f"(|y0| <= {spec['theta_error']:g} rad, ±{spec['speed_error']:.0%} speed, "
            f"±{spec['mismatch']:.0%} mismatch): {verdicts}"
        )

    def hold(r: dict[str, Any] | None) -> str:
        return _hold_text((r or {}).get("hold_factor"))

    def long_run(r: dict[str, Any] | None) -> str:
        if not r:
            return "n/a"
        m = r.get("last_period_max_abs") or {}
        errs = ", ".join(f"{k} {v:.3g}" for k, v in m.items())
        return f"{r.get('t_end_s', 0):g} s: {r.get('verdict')} (last period max: {errs})"

    def window(cfg: dict[str, Any]) -> str:
        if not cfg:
            return "n/a"
        mu = (cfg.get("control") or {}).get("friction_limit")
        return "off" if mu is None else f"|F_s| <= {mu:g} F_n on the model"

    o, ro = s.get("orbit") or {}, rec.get("orbit") or {}
    st, rst = s.get("stabilize") or {}, rec.get("stabilize") or {}
    return [
        ("VHC", motion(s["config"]), motion(rc)),
        ("launch speed (rad/s)", launch(s["config"]), launch(rc)),
        ("friction window of the torque law", window(s["config"]), window(rc)),
        (
            "friction coefficient needed (nominal orbit)",
            o.get("friction_coefficient_required"),
            ro.get("friction_coefficient_required"),
        ),
        ("peak feed-forward torque (N m)", o.get("torque_peak_Nm"), ro.get("torque_peak_Nm")),
        (
            "slowest ball speed (rad/s)",
            o.get("varphi_dot_min_rad_s"),
            ro.get("varphi_dot_min_rad_s"),
        ),
        (
            "largest Floquet multiplier (configured: continuous design; recommended: the "
            "design for the torque held at the control rate, the loop that runs)",
            st.get("floquet_abs_max"),
            rst.get("floquet_abs_max"),
        ),
        ("long realistic run", long_run(s.get("realistic")), long_run(rec.get("realistic"))),
        ("realistic Monte-Carlo", held(s.get("robustness")), held(rec.get("robustness"))),
        (
            "hold factor k99 (k50): the smallest multiple of the [hold] tolerances within "
            "which 99 % (50 %) of the Monte-Carlo runs stayed over their last period",
            hold(s.get("robustness")),
            hold(rec.get("robustness")),
        ),
    ]


def _candidates_html(summary: dict[str, Any]) -> list[str]:
    """The hold stage's table: every candidate, its Monte-Carlo and why it was kept or
    dropped (nothing if the stage did not run)."""
    sel = (summary.get("recommended") or {}).get("candidates")
    if not sel:
        return []

    def num(v: float | None) -> str:
        return "inf" if v is None else f"{v:.3g}"

    spec = sel["spec"]
    rows = [
        "<h3>The candidates of the hold stage</h3>",
        "<p>The design above is the screen; of its admissible motions the report "
        "recommends the one whose realistic Monte-Carlo has the lowest hold factor "
        "k99, a motion that loses the ball in any run only if every candidate does, "
        "ties in the screen's order (<code>reproduce --candidate-runs N</code>; 0 skips "
        f"the stage). Each candidate ran the same {spec['runs']} runs of "
        f"{spec['duration']:g} s (seed {spec['seed']}); the recommended motion's "
        "Monte-Carlo below starts with the kept one's.</p>",
        "<table><tr><th>candidate</th><th>VHC</th><th>launch (rad/s)</th>"
        "<th>screen: hold gap</th><th>held</th><th>off the orbit</th><th>k99</th>"
        "<th>k50</th><th>kept or dropped</th></tr>",
    ]
    for c in sel["candidates"]:
        vhc = ", ".join(f"{k} = {v:.4g}" for k, v in c["vhc"].items() if isinstance(v, float))
        hf = c["hold_factor"]
        rows.append(
            f"<tr><td>{html.escape(c['source'])}</td><td>{html.escape(vhc)}</td>"
            f"<td>{c['launch_speed_rad_s']:.4g}</td><td>{_fmt(c['screen_value'])}</td>"
            f"<td>{c['held']} of {c['runs']}</td><td>{c['off_orbit']}</td>"
            f"<td>{num(hf['k99'])}</td><td>{num(hf['k50'])}</td>"
            f"<td>{html.escape(c['reason'])}</td></tr>"
        )
    rows.append("</table>")
    return rows


def _thesis_table(study: Study, s: dict[str, Any]) -> list[dict[str, Any]]:
    o = s["orbit"] or {}
    ol = s["open_loop"] or {}
    ac = s["admissible_c"] or {}
    upper = ac.get("exact_closed_form_bounds", [None, None])[1] if ac else None
    return [
        {
            "quantity": "max varphi_dot on the orbit (rad/s)",
            "thesis": 4.3125,
            "package": o.get("varphi_dot_max_rad_s"),
            "why": "the launch at varphi = 0 is at a centre, where the speed peaks; the thesis read a simulated curve",
        },
        {
            "quantity": "friction coefficient needed",
            "thesis": 0.22,
            "package": o.get("friction_coefficient_required"),
            "why": "the thesis' ball acceleration drops the centripetal term and uses the unsigned curvature",
        },
        {
            "quantity": "peak torque on the orbit (N m)",
            "thesis": 0.05,
            "package": o.get("torque_peak_Nm"),
            "why": "agrees (thesis: 'about 0.05 N m')",
        },
        {
            "quantity": "open loop: VHC error > 0.1 rad / ball lost (s)",
            "thesis": 2.6,
            "package": ol.get("vhc_error_exceeds_0p1_rad_at_s"),
            "why": "the orbit is unstable; the time depends on the integrator tolerance (rtol 1e-9 here)",
        },
        {
            "quantity": "largest admissible c of the sine VHC",
            "thesis": 0.54,
            "package": upper,
            "why": "eq. 4.29 holds for a point ball; the real ball's path has a larger radius of curvature",
        },
        {
            "quantity": "energy drift with u = 0 (thesis' C vs exact C)",
            "thesis": s["validation"]["energy_drift_thesis_coriolis_max_rel"],
            "package": s["validation"]["energy_drift_exact_max_rel"],
            "why": "the thesis' Coriolis matrix uses the wrong curvature; the circle hides it",
        },
    ]


_TEXT = {
    "frame_shapes_and_ball_paths": "The frame contour and the exact ball-centre path rho = delta_vec + R n for a small and a large ball. For a large ball the path of the centre departs visibly from a scaled copy of the frame.",
    "ball_centre_angle_g_of_phi": "The ball-centre angle varphi = g(phi) against the contact angle phi, in closed form with no look-up table. On a circle the two are equal; on the butterfly they differ by several degrees.",
    "phi_equals_varphi_assumption_error": "The common assumption phi = varphi misplaces the ball centre of the configured robot by up to the amount shown.",
    "circle_validation_general_vs_closed_form": "Dynamics validation: the general model on a circular frame against the circle's closed form (thesis eqs. 2.37-2.39), from rest at the side with u = 0. With F_n <= 0 throughout, the real ball would fall off.",
    "energy_drift_exact_vs_thesis_coriolis": "With u = 0 the total energy must stay constant. The exact model keeps it to integrator precision. The thesis' Coriolis matrix does not, because the circle it was validated on hides its curvature error.",
    "admissible_c_sine_vhc": "Values of c for which the sine VHC has a centre at n pi and a saddle at odd multiples of pi/2 (thesis Fig. 4.4), computed for the actual ball. The exact closed form and the scan agree; the thesis' point-ball bound is looser.",
    "reduced_dynamics_alpha_beta_gamma": "Coefficients of the reduced dynamics alpha varphi_dd + beta varphi_dot^2 + gamma = 0, with the equilibria classified by the sign of gamma'/alpha.",
    "vhc_and_derivatives": "The virtual holonomic constraint and its first two derivatives.",
    "phase_portrait": "Phase portrait of the reduced dynamics: level sets of the integral of motion, the separatrix through the saddle (its launch speed is the minimal one for rolling one way), and the nominal orbit.",
    "nominal_orbit_forces_and_torque": "The torque that keeps the constraint (thesis eq. 4.4), and the normal and friction forces the frame must supply along the nominal orbit.",
    "open_loop_response": "The feed-forward alone: the orbit is unstable, so the integration error grows until the ball leaves the frame.",
    "nominal_vs_open_loop_phase": "The nominal orbit against the open-loop simulation in the phase plane.",
    "stabilized_transverse_error_and_torque": "Transverse-linearization feedback: the transverse error (y, y_dot, I) of the ideal loop decays to integrator precision. The realistic loop adds a 120 Hz camera with 8 ms latency and noise, an encoder, an observer, axle friction, the torque limit and 5 % model mismatch.",
    "floquet_multipliers": "Floquet multipliers of the closed-loop transverse system: all inside the unit circle.",
    "configured_motion_long_realistic_run": "The configured motion's realistic run: the transverse error over its tolerances, the torque against its limit and the friction the ball needs against the friction available, over time (envelopes) and over the last periods against the phase of the orbit (the nominal orbit dashed).",
    "configured_motion_monte_carlo": "The configured motion's realistic Monte-Carlo (random initial errors and model mismatch): each run's largest |y|, |y_dot| and |I| over its last period divided by its tolerance, sorted, coloured by verdict; runs that left the orbit have no last period and are drawn at the top edge. Below 1 is within the tolerance; the dashed line is the hold factor k99, the multiple of the tolerances within which 99 % of the runs stayed.",
    "configured_vs_recommended_motion": "The configured and the recommended motion side by side: their nominal orbits in the phase plane with the saddles of the reduced dynamics, and the friction need and feed-forward torque over one period against the [hardware] limits.",
    "recommended_motion_long_realistic_run": "The recommended motion's long realistic run: the transverse error over its tolerances, the torque against its limit and the friction the ball needs against the friction available (and the torque law's friction window), over time (envelopes) and over the last periods against the phase of the orbit (the nominal orbit dashed).",
    "recommended_motion_monte_carlo": "The recommended motion's realistic Monte-Carlo, drawn as the configured motion's: each run's last-period maxima over the tolerances by verdict, runs off the orbit at the top edge, the hold factor k99 dashed, and the runs per verdict.",
}

_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;margin:0 auto;max-width:1100px;padding:1.5em;color:#222;line-height:1.45}
h1{margin-bottom:.2em} h2{margin-top:2em;border-bottom:1px solid #ddd;padding-bottom:.2em}
table{border-collapse:collapse;margin:1em 0} td,th{border:1px solid #ccc;padding:.3em .6em;text-align:left;vertical-align:top}
th{background:#f3f3f3} figure{margin:1em 0} figure img{max-width:100%;height:auto;border:1px solid #eee}
.player{display:flex;flex-direction:column;align-items:flex-start;gap:.5em}.controls{display:flex;gap:.8em;align-items:center}
canvas{border:1px solid #ccc;background:#fff} #slider{width:320px} code{background:#f5f5f5;padding:0 .2em}
"""


def _fmt(v: Any) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, float):
        return f"{v:.4g}"
    return html.escape(str(v))


def _key_numbers(s: dict[str, Any]) -> list[tuple[str, Any]]:
    o = s["orbit"] or {}
    rows = [
        ("rolling radius R (m)", s["geometry"]["rolling_radius_m"]),
        ("max |phi - varphi| (deg)", s["geometry"]["max_angle_difference_deg"]),
        ("orbit period (s)", o.get("period_s")),
        ("minimal launch speed (rad/s)", s["feasibility"]["min_launch_speed_rad_s"]),
        ("friction coefficient needed", o.get("friction_coefficient_required")),
        ("peak feed-forward torque (N m)", o.get("torque_peak_Nm")),
        ("smallest normal force (N)", o.get("normal_force_min_N")),
        (
            "open loop: VHC error > 0.1 rad at (s)",
            (s["open_loop"] or {}).get("vhc_error_exceeds_0p1_rad_at_s"),
        ),
        ("largest Floquet multiplier", (s["stabilize"] or {}).get("floquet_abs_max")),
        ("ideal stabilized run", (s["stabilized"] or {}).get("status")),
        ("realistic run", (s["realistic"] or {}).get("message")),
        ("ideal stabilized run: verdict", (s["stabilized"] or {}).get("verdict")),
        ("realistic run: verdict", (s["realistic"] or {}).get("verdict")),
        ("robustness: share of runs held", (s["robustness"] or {}).get("success_rate")),
        (
            "robustness: hold factor k99 (k50)",
            _hold_text((s["robustness"] or {}).get("hold_factor")),
        ),
        (
            "robustness: runs per verdict",
            ", ".join(
                f"{k} {v}" for k, v in ((s["robustness"] or {}).get("verdicts") or {}).items()
            ),
        ),
    ]
    return rows


def configured_motion_note(summary: dict[str, Any]) -> str | None:
    """Why the configured motion has no orbit on this robot, or ``None`` if it has one."""
    fe = summary["feasibility"]
    if summary.get("orbit") is not None:
        return None
    if fe["alpha_min"] <= 0 or fe["singular_points_rad"]:
        return (
            f"the configured VHC is singular on this robot (alpha_min = {fe['alpha_min']:.3g} "
            "<= 0): no orbit, no runs of it"
        )
    return (
        "the configured launch does not roll one way on this robot: it needs "
        f"|varphi_dot0| > {fe['min_launch_speed_rad_s']:.4g} rad/s (no orbit, no runs of it)"
    )


def _recommended_note(summary: dict[str, Any]) -> str:
    rec = summary.get("recommended") or {}
    design = rec.get("design") or {}
    if not rec.get("found"):
        return (
            "<p><strong>No recommended motion:</strong> "
            f"{html.escape(str(design.get('message', 'the design did not run')))}</p>"
        )
    note = ""
    if not design.get("converged", True):
        note = " The design stopped on its evaluation budget (quick mode), not its tolerance."
    return f"<p>{html.escape(str(design.get('message', '')))}.{html.escape(note)}</p>"


def _page(summary: dict[str, Any], figures: dict[str, str], anim: list[dict[str, Any]]) -> str:
    parts = [
        "<!doctype html><html lang='en'><head><meta charset='utf-8'>",
        "<meta name='viewport' content='width=device-width, initial-scale=1'>",
        f"<title>Butterfly robot study</title><style>{_CSS}</style></head><body>",
        "<h1>The Butterfly robot: a study</h1>",
        "<p>A ball rolls between two figure-eight plates turned by one motor; nothing holds it. "
        "This page is the output of <code>butterfly-robot reproduce</code>. It covers the exact model, "
        "VHC motion planning, the open-loop feed-forward, and orbital stabilization in an ideal and a realistic loop.</p>",
        "<h2>Animation</h2><p>The frame turns by theta. The ball rolls on it; the line on the ball shows its spin, "
        "and the red curve traces its centre. Choose a run, then press play or drag the slider.</p>",
        player_html(anim),
        "<h2>The configured motion and the recommended one</h2>",
        "<p>The configured motion is the one of the config (the thesis' by default). The "
        "recommended one is the robust design for this robot: the motion whose worst plant "
        "of a ±5 % mismatch set keeps the margins of the config's <code>[hardware]</code> "
        "table (<code>butterfly-robot design-vhc --robust</code>), stabilized for the torque "
        "held at the control rate. <code>reproduce --export FILE</code> writes it as a "
        "config. A run is <em>held</em> when, over its last period, the transverse error "
        "stays within the <code>[hold]</code> tolerances.</p>",
        _recommended_note(summary),
        *(
            [f"<p><strong>The configured motion:</strong> {html.escape(why)}.</p>"]
            if (why := configured_motion_note(summary)) is not None
            else []
        ),
        "<table><tr><th>quantity</th><th>configured motion</th><th>recommended motion</th></tr>",
    ]
    parts += [
        f"<tr><td>{html.escape(k)}</td><td>{_fmt(a)}</td><td>{_fmt(b)}</td></tr>"
        for k, a, b in _side_by_side(summary)
    ]
    parts.append("</table>")
    parts += _candidates_html(summary)
    parts.append("<h2>Key numbers</h2><table><tr><th>quantity</th><th>value</th></tr>")
    parts += [
        f"<tr><td>{html.escape(k)}</td><td>{_fmt(v)}</td></tr>" for k, v in _key_numbers(summary)
    ]
    parts.append(
        "</table><h2>Thesis vs this package</h2><table><tr><th>quantity</th><th>thesis</th><th>package</th><th>why</th></tr>"
    )
    for row in summary["thesis_vs_package"]:
        parts.append(
            f"<tr><td>{html.escape(row['quantity'])}</td><td>{_fmt(row['thesis'])}</td>"
            f"<td>{_fmt(row['package'])}</td><td>{html.escape(row['why'])}</td></tr>"
        )
    parts.append("</table>")
    for name, b64 in figures.items():
        title = name.replace("_", " ")
        parts.append(
            f"<h2>{html.escape(title.capitalize())}</h2><p>{html.escape(_TEXT.get(name, ''))}</p>"
            f"<figure><img alt='{html.escape(title.capitalize())}' "
            f"src='data:image/png;base64,{b64}'>"
            f"<figcaption>figures/{name}.png, .svg</figcaption></figure>"
        )
    parts.append(
        f"<hr><p>butterfly-robot {__version__}; quick mode: {summary['quick']}. "
        "Every number is in <code>summary.json</code>.</p></body></html>"
    )
    return "\n".join(parts)


def reproduce(
    config: RobotConfig,
    out: str | Path,
    *,
    quick: bool = False,
    force: bool = False,
    export: str | Path | None = None,
    progress: Callable[[str], None] | None = None,
    executor: Executor | None = None,
    runs: int | None = None,
    candidate_runs: int | None = None,
) -> ReproduceResult:
    """Run the study for ``config`` and write the report folder ``out``.

    ``runs`` sets the recommended motion's Monte-Carlo runs (default
    :data:`~butterfly_robot.report.study.RECOMMENDED_RUNS`: 200, 4 with ``quick``), and
    ``candidate_runs`` those of each candidate of the hold stage (default
    :data:`~butterfly_robot.studies.candidates.CANDIDATE_RUNS`: 50, 2 with ``quick``;
    0 skips the stage and recommends the screen's optimum).

    ``export`` names a new file for the recommended motion's config (TOML); it must
    not exist (checked before the study). The report folder holds a copy,
    ``recommended.toml``. ``executor`` runs the Monte-Carlos (a Dask cluster through
    :func:`butterfly_robot.cluster.study_executor`; default a local process pool).

    Raises
    ------
    OutputPathError
        ``out`` cannot be written or replaced (see :func:`butterfly_robot.io.write_folder`);
        checked before the study and again when the report is swapped in.
    """
    from butterfly_robot.io import check_new_file, prepare_output_dir

    out = Path(out)
    prepare_output_dir(out, force=force)
    if export is not None:
        check_new_file(export, "--export")
    start = time.perf_counter()

    def say(msg: str) -> None:
        if progress is not None:
            progress(msg)

    figures: list[Background[dict[str, tuple[bytes, bytes]]]] = []

    configured_figures = [n for n in FIGURES if n not in NEEDS_RECOMMENDED]

    def start_figures(configured: Study) -> None:
        # The figures of the configured motion: drawn in a forked child while the
        # recommended motion is designed and run (its figures are drawn at the end).
        # With an executor (a Dask client, whose threads run here) nothing is forked.
        job = Background(
            lambda: draw_figures(configured, configured_figures), enabled=executor is None
        )
        if job.forked:
            say("figures (drawn beside the recommended motion)")
        figures.append(job)

    try:
        study = run_study(
            config,
            quick=quick,
            progress=lambda n, i, k: say(f"[{i}/{k}] {n}"),
            executor=executor,
            on_configured=start_figures,
            runs=runs,
            candidate_runs=candidate_runs,
        )
        say("figures")
        configured_job = figures[0] if figures else None
        # The recommended motion's figures, now that it has run: every other one in a
        # forked child, the others here (the runs' workers have left both cores free).
        late = [n for n in FIGURES if n in NEEDS_RECOMMENDED]
        beside = Background(lambda: draw_figures(study, late[1::2]), enabled=executor is None)
        figures.append(beside)
        if configured_job is not None:
            drawn = configured_job.result()
        else:
            drawn = draw_figures(study, configured_figures)
        drawn.update(draw_figures(study, late[0::2]))
        drawn.update(beside.result())
        drawn = {name: drawn[name] for name in FIGURES}  # page order
    finally:
        for job in figures:
            job.cancel()
    summary = summary_of(study)
    anim = []
    robot = study.stabilizer.robot if study.stabilizer is not None else None
    if robot is not None:
        for label, run in (
            ("stabilized (ideal loop)", study.stabilized),
            ("open loop (feed-forward)", study.open_loop),
            ("realistic loop", study.realistic),
        ):
            if run is not None:
                anim.append(animation_data(robot, run, label))
    rec_stab = study.recommended_stabilizer
    if rec_stab is not None and study.recommended_realistic is not None:
        # The recommended motion first: it is the one a lab would run.
        anim.insert(
            0,
            animation_data(
                rec_stab.robot,
                study.recommended_realistic,
                "recommended motion, realistic loop",
                t_max=ANIMATION_S,
            ),
        )

    def write(folder: Path) -> None:
        figdir = folder / "figures"
        figdir.mkdir()
        embedded = {}
        for name, (svg, png) in drawn.items():
            (figdir / f"{name}.svg").write_bytes(svg)
            (figdir / f"{name}.png").write_bytes(png)
            embedded[name] = base64.b64encode(png).decode("ascii")
        runs = folder / "runs"
        for name, run in (
            ("open_loop", study.open_loop),
            ("stabilized", study.stabilized),
            ("realistic", study.realistic),
            ("recommended_realistic", study.recommended_realistic),
        ):
            if run is not None:
                run.save(runs, name)
        rec = study.recommended
        if rec is not None and rec.config is not None:
            save_config(rec.config, folder / "recommended.toml")
        if study.orbit is not None:
            study.orbit.to_csv(folder / "orbit.csv")
        atomic_write_json(folder / "summary.json", summary)
        atomic_write_text(folder / "index.html", _page(summary, embedded, anim))

    write_folder(out, write, force=force)
    rec = study.recommended
    if export is not None and rec is not None and rec.config is not None:
        save_config(rec.config, export)
    wall = time.perf_counter() - start
    return ReproduceResult(out, summary, wall)
