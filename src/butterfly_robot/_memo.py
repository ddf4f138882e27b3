"""Small per-process memos of built models and compiled libraries (the newest kept)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Generic, TypeVar

__all__ = ["Memo"]

V = TypeVar("V")

_VALUES = (int, float, str, bytes, type(None))


class Memo(Generic[V]):
    """The values built for the newest ``size`` keys (tuples) of this process.

    Parameters
    ----------
    size : int
        Keys kept; the oldest is dropped first.
    by_value : bool
        ``True``: the keys' elements compare with ``==``, and a key that cannot be
        hashed is not kept (a list inside a frame shape could change under the memo).
        ``False``: numbers, strings and bytes compare by value, every other element by
        identity (models and libraries that have no useful equality).
    """

    def __init__(self, size: int, *, by_value: bool) -> None:
        self.size = size
        self.by_value = by_value
        self._items: list[tuple[tuple[Any, ...], V]] = []

    def _same(self, a: tuple[Any, ...], b: tuple[Any, ...]) -> bool:
        if self.by_value:
            return a == b
        return len(a) == len(b) and all(
            (type(x) is type(y) and x == y) if isinstance(x, _VALUES) else x is y
            for x, y in zip(a, b, strict=True)
        )

    def get(self, key: tuple[Any, ...], build: Callable[[], V]) -> V:
        """The value kept for ``key``, or ``build()``, kept from now on."""
        if self.by_value:
            try:
                hash(key)
            except TypeError:
                return build()
        for k, value in self._items:
            if self._same(k, key):
                return value
        value = build()
        self._items.append((key, value))
        del self._items[: -self.size]
        return value

    def clear(self) -> None:
        self._items.clear()
