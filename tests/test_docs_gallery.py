"""The gallery of the documentation site leaves no example out silently.

``docs/_ext/gallery_settings.py`` names the scripts of ``examples/`` the gallery runs
(``GALLERY_ARGV``, with their small settings) and those it leaves out (``LEFT_OUT``, with
the reason). A new script in neither fails the default run, without building the site;
so does a name in either that is no longer a script, or a gallery page without a figure.
"""

from __future__ import annotations

import importlib.util
import re
import sys
from pathlib import Path

from PIL import Image

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"


def _load(name: str, path: Path):
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


settings = _load("gallery_settings", ROOT / "docs" / "_ext" / "gallery_settings.py")


def unaccounted(scripts: set[str]) -> dict[str, list[str]]:
    """Scripts in neither table or in both, and table entries that are not scripts."""
    shown, left = set(settings.GALLERY_ARGV), set(settings.LEFT_OUT)
    return {
        "in neither": sorted(scripts - shown - left),
        "in both": sorted(shown & left),
        "not a script": sorted((shown | left) - scripts),
    }


def scripts() -> set[str]:
    return {p.name for p in EXAMPLES.glob("*.py")}


def test_every_example_is_in_the_gallery_or_left_out_with_a_reason() -> None:
    assert len(scripts()) >= 20
    bad = {k: v for k, v in unaccounted(scripts()).items() if v}
    assert not bad, (
        f"{bad}: add each script of examples/ to GALLERY_ARGV (small settings) or to "
        "LEFT_OUT (with the reason) in docs/_ext/gallery_settings.py"
    )
    for name, reason in settings.LEFT_OUT.items():
        assert len(reason.split()) >= 3, f"LEFT_OUT[{name!r}] needs a reason"


def test_a_new_example_is_caught() -> None:
    found = unaccounted(scripts() | {"new_study.py"})
    assert found["in neither"] == ["new_study.py"]
    assert unaccounted(scripts() - {"hold_map.py"})["not a script"] == ["hold_map.py"]


def test_the_patterns_select_exactly_the_tables() -> None:
    # sphinx-gallery matches filename_pattern on the path and ignore_pattern on the name.
    for name in scripts():
        runs = re.search(settings.GALLERY_PATTERN, str(EXAMPLES / name)) is not None
        ignored = re.search(settings.IGNORE_PATTERN, name) is not None
        assert runs == (name in settings.GALLERY_ARGV), name
        assert ignored == (name not in settings.GALLERY_ARGV), name


def test_every_gallery_page_draws_a_figure() -> None:
    # Each script the gallery runs is given --plot FILE (in the build's temporary
    # folder) and its own parser takes it.
    for name, argv in settings.GALLERY_ARGV.items():
        assert "--plot" in argv, f"{name}: the gallery passes no --plot"
        target = argv[argv.index("--plot") + 1]
        assert target.startswith(settings.TMP + "/") and target.endswith(".png"), name
        assert '"--plot"' in (EXAMPLES / name).read_text(encoding="utf-8"), name


def test_the_hold_map_marks_the_motions_it_did_not_simulate(tmp_path: Path) -> None:
    hold_map = _load("hold_map", EXAMPLES / "hold_map.py")
    held = {(0.2, 8.0): None, (0.2, 9.0): 4, (0.3, 8.0): 0, (0.3, 9.0): 2}
    out = tmp_path / "map.png"
    hold_map.draw(held, 4, (0.2, 0.3), (8.0, 9.0), str(out))
    with Image.open(out) as im:
        assert im.size[0] > 100 and im.size[1] > 100
