"""``reproduce --quick``: files, numbers against the library, images, and a real browser."""

from __future__ import annotations

import html
import json
import math
import os
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from butterfly_robot import Robot, load_config
from butterfly_robot.cli.main import main
from butterfly_robot.loop import SIGMA_ACC_RADIUS
from butterfly_robot.planning import plan
from butterfly_robot.report.figures import FIGURES
from butterfly_robot.report.study import run_study
from butterfly_robot.studies.recommend import RECOMMENDED_I_SATURATION

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
ARTIFACTS = Path(__file__).resolve().parents[1] / "test-artifacts"


@pytest.fixture(scope="module")
def _reproduced(tmp_path_factory):
    """``reproduce --quick`` on the defaults: the report folder and the study behind it."""
    import importlib

    # The module, not the function ``butterfly_robot.report.reproduce`` of the package.
    rep = importlib.import_module("butterfly_robot.report.reproduce")
    out = tmp_path_factory.mktemp("rep") / "report"
    export = out.parent / "recommended.toml"
    studies = []

    def keep(*args, **kwargs):
        studies.append(run_study(*args, **kwargs))
        return studies[-1]

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(rep, "run_study", keep)
        assert main(["reproduce", "--quick", "--out", str(out), "--export", str(export)]) == 0
    return out, studies[0]


@pytest.fixture(scope="module")
def report(_reproduced):
    return _reproduced[0]


@pytest.fixture(scope="module")
def study(_reproduced):
    return _reproduced[1]


def test_report_files(report):
    for name in ("index.html", "summary.json", "orbit.csv"):
        assert (report / name).is_file()
    for stem in FIGURES:
        assert (report / "figures" / f"{stem}.png").is_file()
        assert (report / "figures" / f"{stem}.svg").is_file()
    for run in ("open_loop", "stabilized", "realistic", "recommended_realistic"):
        for ext in ("csv", "npz", "json"):
            assert (report / "runs" / f"{run}.{ext}").is_file()
    assert not list(report.parent.glob(".report.*"))  # no temporary folder left behind


def test_every_image_decodes(report):
    for png in (report / "figures").glob("*.png"):
        with Image.open(png) as im:
            im.verify()
        with Image.open(png) as im:
            assert im.size[0] > 300 and im.size[1] > 200
    for svg in (report / "figures").glob("*.svg"):
        root = ET.parse(svg).getroot()
        assert root.tag.endswith("svg")


def test_summary_numbers_equal_library_calls(report):
    s = json.loads((report / "summary.json").read_text())
    geo = Robot().geometry.summary().to_dict()
    for k, v in geo.items():
        if isinstance(v, float):
            assert s["geometry"][k] == pytest.approx(v, rel=1e-12)
    p = plan(load_config(None))
    assert s["orbit"]["period_s"] == pytest.approx(p.orbit.period, rel=1e-12)
    assert s["orbit"]["friction_coefficient_required"] == pytest.approx(
        p.orbit.friction_coefficient_required, rel=1e-9
    )
    assert s["feasibility"]["min_launch_speed_rad_s"] == pytest.approx(
        p.report.min_launch_speed, rel=1e-12
    )
    assert len(s["feasibility"]["equilibria"]) == len(p.report.equilibria)
    assert s["validation"]["energy_drift_exact_max_rel"] < 1e-9
    assert s["validation"]["energy_drift_thesis_coriolis_max_rel"] > 1e-4
    assert s["stabilize"]["stable"] is True
    # Every number of the thesis table is on the page.
    page = (report / "index.html").read_text()
    for row in s["thesis_vs_package"]:
        assert html.escape(row["quantity"]) in page


def test_recommended_motion_is_designed_run_and_exported(report):
    """The report's recommended motion is the robust design's, its config is exported
    (and copied into the report), its orbit is that config's plan, and its long run and
    Monte-Carlo carry verdicts."""
    from butterfly_robot.planning.robust import MismatchSet

    s = json.loads((report / "summary.json").read_text())
    rec = s["recommended"]
    assert rec["found"] and rec["design"]["success"]
    exported = load_config(report.parent / "recommended.toml")
    assert exported.to_dict() == load_config(report / "recommended.toml").to_dict()
    assert exported.to_dict() == rec["config"]
    # The configured robot with another motion: same ball, frame and hardware.
    base = load_config(None)
    assert exported.params == base.params and exported.hardware == base.hardware
    # It is the candidate the hold stage kept: the design's optimum or one of the other
    # admissible motions the design listed, each run in the same realistic runs.
    sel = rec["candidates"]
    kept = sel["candidates"][sel["kept"]]
    assert [c["kept"] for c in sel["candidates"]].count(True) == 1
    assert exported.vhc.to_config() == kept["vhc"]
    assert exported.launch.varphi_dot == kept["launch_speed_rad_s"]
    screen = [(rec["design"]["vhc"], rec["design"]["launch_speed_rad_s"])] + [
        (c["vhc"], c["launch_speed_rad_s"]) for c in rec["design"]["candidates"]
    ]
    assert [(c["vhc"], c["launch_speed_rad_s"]) for c in sel["candidates"]] == screen
    assert sel["candidates"][0]["source"] == "hold optimum"
    assert all(c["runs"] == 2 and c["hold_factor"]["runs"] == 2 for c in sel["candidates"])
    assert sel["spec"]["seed"] == 0 and sel["spec"]["theta_error"] == 0.05
    p = plan(exported)
    assert rec["orbit"]["friction_coefficient_required"] == pytest.approx(
        p.orbit.friction_coefficient_required, rel=1e-9
    )
    # Every plant of the design's set kept the hardware margins (the design's metrics are
    # its worst plant's), and so does the nominal orbit.
    hw = exported.hardware
    # The design accepts a constraint value down to -1e-6; the torque's is scaled by 10.
    i = sel["kept"]
    worst = rec["design"]["metrics"] if i == 0 else rec["design"]["candidates"][i - 1]["metrics"]
    assert worst["friction"] <= hw.friction_coefficient - hw.friction_margin + 1e-6
    assert worst["torque"] <= 0.5 * hw.torque_limit + 1e-7
    assert p.within_hardware
    # Its controller keeps the torque within the friction the design allowed the orbit.
    assert exported.control.friction_limit == hw.friction_coefficient - hw.friction_margin
    # Its feedback on a ball too fast is bounded; its observer estimates the ball radius
    # and trusts the rest of the model as a calibrated one deserves.
    assert exported.control.i_saturation == RECOMMENDED_I_SATURATION
    assert exported.loop["observer_sigma_acc"] == SIGMA_ACC_RADIUS
    assert rec["design"]["robust"]["ball_radius"] == MismatchSet().ball_radius
    assert rec["realistic"]["verdict"] in (
        "held",
        "completed_not_held",
        "slipped",
        "torque_saturated",
        "rolled_back",
    )
    mc = rec["robustness"]
    assert mc["runs"] == 4 and sum(mc["verdicts"].values()) == 4
    assert mc["spec"]["theta_error"] == 0.05 and mc["spec"]["speed_error"] == 0.1
    page = (report / "index.html").read_text()
    assert "recommended motion" in page and f"{exported.vhc.c:.4g}" in page
    assert "The candidates of the hold stage" in page and html.escape(kept["reason"]) in page


def test_page_is_self_contained(report):
    page = (report / "index.html").read_text()
    assert "http://" not in page and "https://" not in page
    assert page.count("data:image/png;base64,") == len(FIGURES)


def test_animate_command_writes_gif_and_html(report, tmp_path):
    run = report / "runs" / "stabilized.json"
    assert main(["animate", "--run", str(run), "--out", str(tmp_path / "robot.gif")]) == 0
    with Image.open(tmp_path / "robot.gif") as im:
        assert im.n_frames > 10
    assert main(["animate", "--run", str(run), "--out", str(tmp_path / "robot.html")]) == 0
    assert "anim-data" in (tmp_path / "robot.html").read_text()
    assert main(["animate", "--run", str(run), "--out", str(tmp_path / "robot.avi")]) == 2


def _need_browser():
    if not Path(CHROMIUM).exists():
        if os.environ.get("CI"):
            pytest.fail("CI must install Debian's chromium (see .ci/run)")
        pytest.skip("chromium is not installed (apt-get install chromium chromium-driver)")
    return pytest.importorskip("playwright.sync_api")


def test_report_in_a_real_browser(report, tmp_path):
    pw = _need_browser()
    errors: list[str] = []
    with pw.sync_playwright() as p:
        # A fresh profile folder; Playwright passes it as --user-data-dir.
        browser = p.chromium.launch_persistent_context(
            str(tmp_path / "profile"),
            executable_path=CHROMIUM,
            headless=True,
            viewport={"width": 1200, "height": 1000},
            args=[
                "--no-sandbox",
                "--disable-gpu",
                "--disable-background-networking",
                "--disable-component-update",
                "--disable-sync",
                "--no-first-run",
            ],
        )
        page = browser.new_page()
        page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto((report / "index.html").resolve().as_uri())
        page.wait_for_load_state("load")
        images = page.eval_on_selector_all(
            "img",
            "els => els.map(e => [e.complete && e.naturalWidth, e.naturalHeight, e.alt])",
        )
        # Every figure, the new ones of both motions too, is on the page, loaded (no
        # broken image: a broken one has no natural size) and has its alt text.
        assert len(images) == len(FIGURES)
        assert all(w and w > 0 and h > 0 for w, h, _ in images), images
        alts = [alt for _, _, alt in images]
        assert alts == [name.replace("_", " ").capitalize() for name in FIGURES]
        for name in (
            "configured_motion_long_realistic_run",
            "configured_motion_monte_carlo",
            "configured_vs_recommended_motion",
            "recommended_motion_long_realistic_run",
            "recommended_motion_monte_carlo",
        ):
            assert name in FIGURES
        assert page.locator("canvas#robot").count() == 1
        t0 = page.inner_text("#time")
        img0 = page.evaluate("document.getElementById('robot').toDataURL()")
        page.click("#play")
        page.wait_for_timeout(700)
        t1 = page.inner_text("#time")
        img1 = page.evaluate("document.getElementById('robot').toDataURL()")
        assert t1 != t0, "pressing play must advance the time display"
        assert img1 != img0, "pressing play must change the drawing"
        page.click("#play")  # pause
        page.eval_on_selector(
            "#slider",
            "s => { s.value = Math.floor(s.max / 2); s.dispatchEvent(new Event('input')); }",
        )
        t2 = page.inner_text("#time")
        assert t2 != t1, "the slider must move the animation"
        secs = float(t2.split("=")[1].split()[0])
        assert math.isfinite(secs) and secs > 0
        ARTIFACTS.mkdir(exist_ok=True)
        page.screenshot(path=str(ARTIFACTS / "report.png"), full_page=False)
        browser.close()
    assert errors == [], errors
    assert np.isfinite(secs)


def test_reproduce_refuses_an_existing_export_before_the_study(tmp_path, capsys):
    """--export never overwrites: a file of the user's is refused before any work, and
    neither it nor a report folder is touched."""
    mine = tmp_path / "mine.toml"
    mine.write_text("# my notes\n")
    out = tmp_path / "rep"
    assert main(["reproduce", "--quick", "--out", str(out), "--export", str(mine)]) == 2
    assert mine.read_text() == "# my notes\n"
    assert not out.exists()
    assert "does not overwrite" in capsys.readouterr().err


@pytest.mark.slow
def test_steps_beside_each_other_give_the_same_report(report, tmp_path, monkeypatch):
    """The figures drawn in a forked child and the long runs beside their Monte-Carlos
    give the report of the serial route: the same summary (timings aside) and the same
    figures to the byte."""
    monkeypatch.setattr("butterfly_robot._background.fork_available", lambda: False)
    out = tmp_path / "serial"
    assert main(["reproduce", "--quick", "--out", str(out)]) == 0
    forked = json.loads((report / "summary.json").read_text())
    serial = json.loads((out / "summary.json").read_text())
    assert set(forked.pop("timings_s")) == set(serial.pop("timings_s"))
    assert forked == serial
    for png in sorted((report / "figures").glob("*.png")):
        assert png.read_bytes() == (out / "figures" / png.name).read_bytes(), png.name


# --- No figure without data -------------------------------------------------------------


def _finite(values) -> bool:
    a = np.asarray(values, dtype=float)
    return a.size > 0 and bool(np.any(np.isfinite(a)))


def _holds_data(ax) -> bool:
    """``ax`` draws data: a line in data coordinates (reference lines such as
    ``axhline`` are in axes coordinates along one side, or marked ``gid="reference"``),
    a bar of non-zero height, a collection (points, segments, areas) or an image, with
    finite values."""
    for line in ax.get_lines():
        if line.get_gid() == "reference" or line.get_transform() != ax.transData:
            continue
        x, y = line.get_xdata(), line.get_ydata()
        if _finite(np.asarray(x, dtype=float) + np.asarray(y, dtype=float)):
            return True
    for patch in ax.patches:  # a bar of zero length (either way: bar or barh) is no data
        w = getattr(patch, "get_width", lambda: 0.0)()
        h = getattr(patch, "get_height", lambda: 0.0)()
        if np.isfinite(w * h) and w * h != 0:
            return True
    for coll in ax.collections:
        offsets = np.asarray(coll.get_offsets(), dtype=float)
        if offsets.size and _finite(offsets.sum(axis=1)):
            return True
        if any(_finite(p.vertices.sum(axis=1)) for p in coll.get_paths() if len(p.vertices)):
            return True
    return any(_finite(im.get_array()) for im in ax.images)


def _says_why(ax) -> str:
    """The note of an axis that has nothing to draw ("" if none)."""
    return " ".join(t.get_text() for t in ax.texts if t.get_gid() == "no-data").strip()


def _empty_axes(fig, allow_notes: bool) -> list[str]:
    bad = []
    for k, ax in enumerate(fig.axes):
        if not ax.get_visible() or (not ax.axison and not ax.texts):
            continue
        if _holds_data(ax):
            continue
        if allow_notes and _says_why(ax):
            continue
        bad.append(f"axis {k} ({ax.get_title() or ax.get_ylabel()!r})")
    return bad


def _failed_run(run, finite_samples):
    """``run`` as if it had failed after ``finite_samples`` samples (the next one
    non-finite, as an integration that blew up)."""
    from dataclasses import replace

    k = finite_samples + 1
    states = np.array(run.states[:k], dtype=float)
    states[finite_samples:] = np.nan
    verdict = {**run.metadata["verdict"], "verdict": "failed", "verdict_reason": "blew up"}
    return replace(
        run,
        status="failed",
        message="the state became non-finite",
        **{f: np.array(getattr(run, f)[:k]) for f in ("t", "u", "normal_force", "friction_force")},
        states=states,
        energy=np.array(run.energy[:k]),
        vhc_error=np.array(run.vhc_error[:k]),
        iom_error=np.array(run.iom_error[:k]),
        metadata={**run.metadata, "verdict": verdict},
    )


def _runs_fail(study):
    """The defaults' study as on a robot whose runs all fail: both long runs fail early
    (the recommended one at its first step) and every Monte-Carlo run leaves the orbit."""
    from dataclasses import replace

    def off(rr):
        kinds = ("slipped", "rolled_back", "failed", "contact_lost", "torque_saturated")
        runs = tuple(
            replace(r, verdict=kinds[i % len(kinds)], last_period_max=(math.nan,) * 3)
            for i, r in enumerate(rr.runs)
        )
        return replace(rr, runs=runs)

    return replace(
        study,
        realistic=_failed_run(study.realistic, 3),
        robustness=off(study.robustness),
        recommended_realistic=_failed_run(study.recommended_realistic, 1),
        recommended_robustness=off(study.recommended_robustness),
    )


def _no_motion(study):
    """The defaults' study as on a robot with no admissible motion: no orbit, stabilizer
    or runs of the configured motion, no recommended motion."""
    from dataclasses import replace

    from butterfly_robot.studies.recommend import RecommendedMotion

    return replace(
        study,
        interval=None,
        orbit=None,
        portrait=None,
        open_loop=None,
        stabilizer=None,
        stabilized=None,
        realistic=None,
        robustness=None,
        recommended=RecommendedMotion(study.recommended.design, None),
        recommended_orbit=None,
        recommended_stabilizer=None,
        recommended_realistic=None,
        recommended_robustness=None,
        recommended_feasibility=None,
    )


@pytest.mark.parametrize("case", ["defaults", "runs_fail", "no_motion"])
def test_no_figure_without_data(study, case):
    """Every figure of FIGURES, drawn for the defaults, has data on every axis; drawn
    for a robot whose runs all failed, or that has no motion at all, every axis has data
    or says in its own area why it has none. So an empty plot cannot come back."""
    import matplotlib.pyplot as plt

    s = {"defaults": lambda s: s, "runs_fail": _runs_fail, "no_motion": _no_motion}[case](study)
    problems = {}
    for name, fn in FIGURES.items():
        fig = fn(s)
        try:
            bad = _empty_axes(fig, allow_notes=case != "defaults")
        finally:
            plt.close(fig)
        if bad:
            problems[name] = bad
    assert problems == {}, problems


def _scatter_points(ax):
    """``(in data coordinates, at the top edge)``: the runs drawn on a Monte-Carlo panel."""
    inside, top = [], []
    for coll in ax.collections:
        xy = np.asarray(coll.get_offsets(), dtype=float)
        if coll.get_offset_transform() == ax.transData:
            inside.append(xy)
        else:
            top.append(xy)
    cat = lambda a: np.concatenate(a) if a else np.zeros((0, 2))  # noqa: E731
    return cat(inside), cat(top)


def _mixed(study):
    """The defaults' study with every other Monte-Carlo run off the orbit (slipped)."""
    from dataclasses import replace

    def mix(rr):
        runs = tuple(replace(r, verdict="slipped") if i % 2 else r for i, r in enumerate(rr.runs))
        return replace(rr, runs=runs)

    return replace(
        study,
        robustness=mix(study.robustness),
        recommended_robustness=mix(study.recommended_robustness),
    )


@pytest.mark.parametrize("case", ["defaults", "runs_fail", "mixed"])
def test_monte_carlo_figure_draws_every_run(study, case):
    """Each panel of the Monte-Carlo figures draws every run: those on the orbit at
    their last-period maximum over the tolerance, the others at the top edge (and the
    legend says so); the hold factor k99 is marked where it is finite; the bar of
    verdicts counts every run."""
    import matplotlib.pyplot as plt

    from butterfly_robot.report.figures import configured_monte_carlo, recommended_monte_carlo

    s = {"defaults": lambda s: s, "runs_fail": _runs_fail, "mixed": _mixed}[case](study)
    for fn, rr in (
        (configured_monte_carlo, s.robustness),
        (recommended_monte_carlo, s.recommended_robustness),
    ):
        ratios = np.array([r.hold_ratios() for r in rr.runs])
        hf = rr.hold_factor()
        fig = fn(s)
        try:
            panels, bars = fig.axes[:3], fig.axes[3]
            for j, ax in enumerate(panels):
                inside, top = _scatter_points(ax)
                on = np.isfinite(ratios[:, j])
                assert len(inside) + len(top) == len(rr.runs)
                assert len(top) == int(np.sum(~on))
                np.testing.assert_allclose(np.sort(inside[:, 1]), np.sort(ratios[on, j]))
                levels = [line.get_ydata()[0] for line in ax.get_lines()]
                assert 1.0 in levels  # the tolerance
                if math.isfinite(hf.k99):
                    assert hf.k99 in levels
            heights = [p.get_width() for p in bars.patches]
            assert sum(heights) == len(rr.runs)
            legend = " ".join(t.get_text() for t in fig.legends[0].get_texts())
            assert ("top edge" in legend) == bool(np.any(~np.isfinite(ratios)))
            assert "k99" in legend
        finally:
            plt.close(fig)
