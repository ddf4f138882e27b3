"""The API reference of the documentation site lists every public name of every room.

``docs/api/<room>.rst`` lists a room's names by hand (autosummary entries), so that the
reference is reviewed like any page; this test makes a name that is added to a room's
``__all__`` and not to its page fail the default run, without building the site. The
rooms are read from the source (``ast``), not imported: each top-level module and
package of ``butterfly_robot`` whose name does not start with ``_``; a package without
``__all__`` of its own (``cli``, ``studies``) stands for its public submodules that
have one.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "butterfly_robot"
API = ROOT / "docs" / "api"


def _all_of(path: Path) -> list[str] | None:
    """The literal ``__all__`` of a module's source, or None if it has none."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    for node in tree.body:
        targets = node.targets if isinstance(node, ast.Assign) else []
        if isinstance(node, ast.AnnAssign):
            targets = [node.target]
        if any(isinstance(t, ast.Name) and t.id == "__all__" for t in targets):
            assert node.value is not None
            return list(ast.literal_eval(node.value))
    return None


def rooms() -> dict[str, list[str]]:
    """``{"model": [...], "studies.recommend": [...], ...}``: each room's ``__all__``."""
    found: dict[str, list[str]] = {}
    for path in sorted(SRC.iterdir()):
        name = path.stem if path.suffix == ".py" else path.name
        if name.startswith("_") or not (path.suffix == ".py" or (path / "__init__.py").is_file()):
            continue
        if path.suffix == ".py":
            names = _all_of(path)
            if names is not None:
                found[name] = names
            continue
        names = _all_of(path / "__init__.py")
        if names is not None:
            found[name] = names
            continue
        for module in sorted(path.glob("*.py")):
            if module.stem.startswith("_"):
                continue
            sub = _all_of(module)
            if sub is not None:
                found[f"{name}.{module.stem}"] = sub
    return found


def listed(page: Path) -> set[str]:
    """The last component of every autosummary entry of ``page``."""
    text = page.read_text(encoding="utf-8")
    names: set[str] = set()
    for block in re.finditer(r"^\.\. autosummary::\n((?:[ \t]+.*\n|\n)+)", text, re.M):
        for line in block.group(1).splitlines():
            entry = line.strip()
            if entry and not entry.startswith(":"):
                names.add(entry.lstrip("~").rsplit(".", 1)[-1])
    return names


ROOMS = rooms()


def test_the_rooms_are_found() -> None:
    # The rooms of docs/architecture.md that have public names, so that a change in the
    # discovery above cannot make the test below check nothing.
    for room in ("model", "planning", "control", "simulation", "deploy", "identification"):
        assert room in ROOMS
    assert {"studies.recommend", "studies.robustness", "cli.main"} <= set(ROOMS)


@pytest.mark.parametrize("room", sorted(ROOMS))
def test_every_public_name_is_in_the_api_reference(room: str) -> None:
    page = API / f"{room}.rst"
    assert page.is_file(), f"docs/api/{room}.rst is missing: add the room's page"
    missing = sorted(set(ROOMS[room]) - listed(page))
    assert not missing, f"docs/api/{room}.rst does not list {missing} of {room}.__all__"
    index = (API / "index.rst").read_text(encoding="utf-8")
    assert re.search(rf"^\s+{re.escape(room)}\s*$", index, re.M), (
        f"docs/api/index.rst's toctree does not include {room}"
    )


def test_the_top_level_names_are_in_the_api_reference() -> None:
    names = _all_of(SRC / "__init__.py")
    assert names
    page = API / "butterfly_robot.rst"
    missing = sorted(set(names) - listed(page) - {"__version__"})
    assert not missing, f"docs/api/butterfly_robot.rst does not list {missing}"
    assert "__version__" in page.read_text(encoding="utf-8")


def test_a_missing_name_is_caught(tmp_path: Path) -> None:
    # The check above fails on a page without one of the room's names.
    page = tmp_path / "model.rst"
    text = (API / "model.rst").read_text(encoding="utf-8")
    page.write_text(re.sub(r"^   Robot\n", "", text, flags=re.M), encoding="utf-8")
    assert "Robot" in listed(API / "model.rst")
    assert "Robot" not in listed(page)
