"""The README's first picture: the report's animation of the recommended motion.

    butterfly-robot reproduce --out report
    butterfly-robot animate --run report/runs/recommended_realistic.json --out rec.html
    python examples/report_screenshot.py rec.html docs/images/report_animation.png --time 12

Opens a report folder's ``index.html``, or the page of ``animate``, in Debian's
Chromium through Playwright (the test extra has it), picks the first run of the player
(in a report, the recommended motion's realistic run), moves the slider to ``--time``
seconds, and saves the player as a PNG. The output must be a new file.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
from pathlib import Path

from butterfly_robot.io import check_new_file


def main(report: Path, out: Path, time_s: float = 12.0) -> Path:
    from playwright.sync_api import sync_playwright

    check_new_file(out, "OUT")
    chromium = shutil.which("chromium") or "/usr/bin/chromium"
    with tempfile.TemporaryDirectory() as profile, sync_playwright() as p:
        browser = p.chromium.launch_persistent_context(
            profile,
            executable_path=chromium,
            headless=True,
            viewport={"width": 1100, "height": 1000},
            args=["--no-sandbox", "--disable-gpu", "--no-first-run"],
        )
        page = browser.new_page()
        html = report / "index.html" if report.is_dir() else report
        page.goto(html.resolve().as_uri())
        page.wait_for_load_state("load")
        page.select_option("#run", index=0)
        # The slider counts frames; the time label says where it is.
        page.eval_on_selector(
            "#slider",
            f"""s => {{
                const data = JSON.parse(document.getElementById('anim-data').textContent)[0];
                let i = data.t.findIndex(t => t >= {time_s});
                s.value = i < 0 ? s.max : i;
                s.dispatchEvent(new Event('input'));
            }}""",
        )
        page.locator(".player").screenshot(path=str(out))
        browser.close()
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("report", type=Path)
    ap.add_argument("out", type=Path)
    ap.add_argument("--time", type=float, default=12.0, help="seconds into the run")
    a = ap.parse_args()
    print(f"wrote {main(a.report, a.out, a.time)}")
