"""Which example scripts the gallery runs, and the small settings it gives each.

sphinx-gallery runs every script of ``examples/`` that matches :data:`GALLERY_PATTERN`
at build time, with ``sys.argv[1:]`` set to :data:`GALLERY_ARGV` (``reset_argv``). The
scripts' own defaults are the full-size runs that README and ``docs/`` quote, with their
commands; the gallery's settings only make each page take seconds, so its numbers are
those of the small run shown on the page, not the documented ones.
"""

from __future__ import annotations

import ast
import tempfile
from pathlib import Path
from typing import Any

#: Stands for a new temporary folder of each build: scripts that write files write
#: there, never into the repository.
TMP = "TMP"

#: ``sys.argv[1:]`` per script: small runs (the full-size command is in each page's
#: docstring, which the page shows first).
GALLERY_ARGV: dict[str, list[str]] = {
    "thesis_study.py": ["--plot", f"{TMP}/open_loop_error.png"],
    "custom_shape.py": ["--fast", "--plot", f"{TMP}/custom_shape.png"],
    "radius_gap_scan.py": [
        *("--c", "0.3", "0.4", "--above", "0.3", "1.0", "2.0"),
        *("--plot", f"{TMP}/radius_gap.png"),
    ],
    "loop_sensitivity.py": ["--plot", f"{TMP}/loop_sensitivity.png"],
    "geometry_fit.py": ["--bootstrap", "10", "--plot", f"{TMP}/geometry_fit.png"],
    "identify_synthetic.py": [
        *(f"{TMP}/identify_logs", "--bootstrap", "10"),
        *("--plot", f"{TMP}/identified.png"),
    ],
    # The hold-aware motion: 4 runs of the defaults' motion hold none at any sigma_acc.
    "sigma_sweep.py": [
        *("--runs", "4", "--sigma", "0.05", "0.01", "0.005"),
        *("--config", "@recommended_hold.toml", "--plot", f"{TMP}/sigma_sweep.png"),
    ],
    "hold_map.py": [
        *("--runs", "4", "--c", "0.25", "0.3", "--launch", "8.0", "9.0"),
        *("--plot", f"{TMP}/hold_map.png"),
    ],
}

#: The scripts the gallery leaves out, and why (their commands stay in their docstrings
#: and in the pages that quote them).
LEFT_OUT: dict[str, str] = {
    "report_screenshot.py": "drives a browser (Chromium through Playwright) on a report",
    "stabilized_realistic.py": "writes its animation into the working directory",
    "vhc_design_study.py": "design optima: minutes even with --fast",
    "hold_budget.py": "a robust design per case before its study: minutes",
    "hold_ceiling.py": "studies of 200 runs per variant and seed: minutes",
    "hold_factors.py": "a robust design per robot before its study: minutes",
    "weight_sweep.py": "18 designs and studies: minutes",
    "radius_budget.py": "studies with a design per plant: minutes",
    "radius_estimation.py": "several studies per motion: minutes",
    "plant_substeps.py": "a 20 s run replayed at several substeps: minutes",
    "sampled_offset_free.py": "return maps of the nonlinear loop: about 30 s of CPU and more",
    "observer_tuning.py": "one 6 s realistic run per sigma_acc: over a minute",
    "radius_floor.py": (
        "designs the recommended motion first (about a minute) even for --part geometry"
        " --seeds 0 --duration 5: about 2 minutes with the defaults"
    ),
}

_EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
_IN = sorted(GALLERY_ARGV)
_OUT = sorted(p.name for p in _EXAMPLES.glob("*.py") if p.name not in GALLERY_ARGV)

#: The scripts the gallery runs (a regular expression on the path).
GALLERY_PATTERN = r"/(" + "|".join(n.removesuffix(".py") for n in _IN) + r")\.py$"
#: The scripts it leaves out (neither run nor shown), with the reason in
#: :data:`LEFT_OUT`.
IGNORE_PATTERN = r"^(" + "|".join(n.removesuffix(".py") for n in _OUT) + r")\.py$"


def reset_argv(gallery_conf: dict[str, Any], script_vars: dict[str, Any]) -> list[str]:
    """``sys.argv[1:]`` of the script sphinx-gallery is about to run (``@NAME``: the
    file ``examples/NAME``; ``TMP/...``: in a new temporary folder)."""
    # The scripts are command-line programs: they read their own ``__file__`` (to find
    # the configs beside them) and ``__doc__`` (their --help), which sphinx-gallery's
    # namespace leaves out.
    src = Path(script_vars["src_file"])
    namespace = script_vars.get("example_globals")
    if isinstance(namespace, dict):
        namespace["__file__"] = str(src)
        namespace["__doc__"] = ast.get_docstring(ast.parse(src.read_text())) or ""
    out = []
    for a in GALLERY_ARGV.get(src.name, []):
        if a.startswith("@"):
            a = str(_EXAMPLES / a[1:])
        elif a.startswith(TMP + "/"):
            a = str(Path(tempfile.mkdtemp(prefix="butterfly-robot-gallery-")) / a[len(TMP) + 1 :])
        out.append(a)
    return out
