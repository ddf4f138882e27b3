"""The numbers of README.md and docs/ against their registry, docs/numbers.toml.

The default run checks that every registered text is still on its page and prints the
registered value (a number edited by hand on a page or in the registry fails). The
slow run recomputes every number with its source and compares it at its printed
precision, or with its band or bound (``python -m pytest -m slow tests/test_numbers.py``).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from butterfly_robot.perf.numbers import Number, agrees, check_page, load_registry, recompute

ROOT = Path(__file__).resolve().parents[1]
REGISTRY = load_registry(ROOT / "docs" / "numbers.toml")


def test_the_registry_is_not_empty_and_its_ids_are_unique() -> None:
    assert len(REGISTRY) >= 25
    assert len({n.id for n in REGISTRY}) == len(REGISTRY)


@pytest.mark.parametrize("number", REGISTRY, ids=lambda n: n.id)
def test_the_number_is_on_its_page(number: Number) -> None:
    assert check_page(number, ROOT) == []


def test_a_number_changed_by_hand_is_caught(tmp_path: Path) -> None:
    """A page whose number differs in one digit from the registry's fails the check."""
    number = next(n for n in REGISTRY if n.id == "plan.period")
    page = tmp_path / number.page
    page.parent.mkdir(parents=True, exist_ok=True)
    page.write_text(number.text.replace("1.94823", "1.94824"), encoding="utf-8")
    assert check_page(number, tmp_path)
    page.write_text(number.text, encoding="utf-8")
    assert check_page(number, tmp_path) == []


def test_precision_is_half_a_unit_of_the_last_printed_digit() -> None:
    n = Number("x", "p", "1.94823", "1.94823", 1.94823, "cmd:x", "k", digits=6)
    assert agrees(n, 1.948234) and agrees(n, 1.948225)
    assert not agrees(n, 1.948236) and not agrees(n, 1.948224)
    d = Number("x", "p", "4.350", "4.350", 4.35, "cmd:x", "k", decimals=3)
    assert agrees(d, 4.3504) and not agrees(d, 4.3506)


@pytest.mark.slow
@pytest.mark.parametrize("number", REGISTRY, ids=lambda n: n.id)
def test_the_number_recomputes(number: Number) -> None:
    value = recompute(number, ROOT)
    assert agrees(number, value), f"{number.id}: recomputed {value!r}, page says {number.printed}"
