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
from butterfly_robot.studies.recommend import RECOMMENDED_I_SATURATION

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
ARTIFACTS = Path(__file__).resolve().parents[1] / "test-artifacts"


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("rep") / "report"
    export = out.parent / "recommended.toml"
    assert main(["reproduce", "--quick", "--out", str(out), "--export", str(export)]) == 0
    return out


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
    assert exported.vhc.to_config() == rec["design"]["vhc"]
    p = plan(exported)
    assert rec["orbit"]["friction_coefficient_required"] == pytest.approx(
        p.orbit.friction_coefficient_required, rel=1e-9
    )
    # Every plant of the design's set kept the hardware margins (the design's metrics are
    # its worst plant's), and so does the nominal orbit.
    hw = exported.hardware
    # The design accepts a constraint value down to -1e-6; the torque's is scaled by 10.
    worst = rec["design"]["metrics"]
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
        widths = page.eval_on_selector_all(
            "img", "els => els.map(e => e.complete && e.naturalWidth)"
        )
        assert len(widths) == len(FIGURES) and all(w and w > 0 for w in widths)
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
