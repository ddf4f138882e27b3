"""Public names that load on first use (PEP 562), for the package ``__init__`` files."""

from __future__ import annotations

import importlib
import importlib.util
from collections.abc import Callable
from typing import Any


def lazy_attributes(
    package: str, names: dict[str, str], namespace: dict[str, Any]
) -> Callable[[str], Any]:
    """A module ``__getattr__``: ``names`` maps a public name to its submodule of
    ``package``; the first access imports it and keeps the value in ``namespace``.
    A submodule's own name gives the submodule, as an eager ``__init__`` would."""

    def __getattr__(name: str) -> Any:
        module = names.get(name)
        if module is None:
            if importlib.util.find_spec(f"{package}.{name}") is None:
                raise AttributeError(f"module {package!r} has no attribute {name!r}")
            value = importlib.import_module(f"{package}.{name}")
            namespace[name] = value
            return value
        value = getattr(importlib.import_module(f"{package}.{module}"), name)
        namespace[name] = value
        return value

    return __getattr__
