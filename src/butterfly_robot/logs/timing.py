"""Time stamps as printed: their resolution, and an increasing time line within it.

A loop that prints its time with about six significant digits (``t=10.0181``) can
print two samples with one time stamp, because the stamp is rounded. The rule here
(``docs/logs.md``): the printed resolution of a stamp is one unit in its last printed
digit (``10.0181``: 1e-4 s; ``10.018``: 1e-3 s; ``0``: 1 s), so the true time lies
within half a unit of the printed value. A log printed with ``%g`` (C's default for
``std::cout``) drops trailing zeros: there ``10.018`` is ``10.0180`` and its unit is
1e-4 s. Such a log is told from its stamps (at least 20 with a decimal point, and none
of them ending in 0 after it); its stamps then get the unit of the most significant
digits any stamp shows (6 for the real recordings: ``10.018`` -> 1e-4 s, ``5`` -> 1e-5 s).
Where printed times repeat or step back, the
samples concerned (a *cluster*: consecutive samples joined by steps that do not
increase) are given times that increase strictly and stay within their rounding
intervals, between the neighbours that are kept: each sample's interval is narrowed
to what the order allows (a running maximum of the lower ends from the left, a
running minimum of the upper ends from the right), and the cluster's k samples are
placed at the fractions 1/(k+1), ..., k/(k+1) of their narrowed intervals. No sample
moves outside what was printed. When no such time line exists (the step back is
larger than the printed digits can explain) the log is refused at that line.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from decimal import Decimal, InvalidOperation

import numpy as np
from numpy.typing import NDArray

__all__ = ["TIME_RULE", "Resolution", "Retimed", "TimeStepError", "printed_unit", "retime"]

FloatArray = NDArray[np.float64]

#: A narrowed interval shorter than this fraction of its half unit counts as empty
#: (the float arithmetic of ``t +- half`` cannot tell it from a point).
_EMPTY = 1e-6

#: The rule, as the summaries name it.
TIME_RULE = (
    "printed times that repeat or step back within their rounding (half a unit of the "
    "last printed digit) are spread to increase strictly inside it"
)


class TimeStepError(ValueError):
    """Time steps back by more than the printed digits can explain.

    Attributes
    ----------
    index : int
        The sample where the time goes back (its predecessor is ``index - 1``).
    unit : float
        The printed resolution there (s).
    """

    def __init__(self, index: int, unit: float) -> None:
        super().__init__(index, unit)
        self.index = index
        self.unit = unit


@dataclass(frozen=True)
class Retimed:
    """The time line after :func:`retime`.

    Attributes
    ----------
    t : ndarray, shape (N,)
        Strictly increasing times (s); equal to the printed ones outside the clusters.
    changed : int
        Samples whose time was changed.
    clusters : int
        Groups of consecutive samples re-timed together.
    max_shift : float
        Largest change of a time (s); at most half that sample's printed unit.
    """

    t: FloatArray
    changed: int
    clusters: int
    max_shift: float


def printed_unit(text: str) -> float:
    """One unit in the last printed digit of a number (s for a time stamp).

    ``"10.0181"`` -> 1e-4, ``"10.018"`` -> 1e-3, ``"5"`` -> 1, ``"1.5e-05"`` -> 1e-6.
    A number printed in full precision (``repr``) gets the unit of its last digit too.
    """
    mant, _, exp = text.strip().lower().partition("e")
    decimals = len(mant.split(".", 1)[1]) if "." in mant else 0
    try:
        e = int(exp) if exp else 0
    except ValueError:
        e = 0
    return float(10.0 ** (e - decimals))


def _significant(text: str) -> int:
    m = text.lstrip("+-").replace(".", "").lstrip("0")
    return len(m) or 1


@dataclass(frozen=True)
class Resolution:
    """How a log's time stamps were printed.

    Attributes
    ----------
    significant : int or None
        Significant digits of a ``%g``-style log (trailing zeros dropped); None: the
        unit is read from each stamp's decimals (:func:`printed_unit`).
    """

    significant: int | None = None

    @classmethod
    def from_texts(cls, texts: Sequence[str]) -> Resolution:
        """Tell the style from all the stamps of a log."""
        joined = "\n".join(texts)
        if "e" in joined or "E" in joined:
            return cls(None)
        if joined.count(".") < 20 or re.search(r"\.\d*0$", joined, re.MULTILINE):
            return cls(None)
        # The most significant digits of a stamp with a decimal point (at most its
        # length - 1): look at the longest stamps first, and stop once no shorter stamp
        # can show more digits than found.
        best = 0
        for length in sorted(set(map(len, texts)), reverse=True):
            if length - 1 <= best:
                break
            for s in texts:
                if len(s) == length and "." in s:
                    best = max(best, _significant(s))
                    if best >= length - 1:
                        break
        return cls(best)

    def unit(self, text: str) -> float:
        """One unit of the stamp's last significant digit (s)."""
        if self.significant is None:
            return printed_unit(text)
        try:
            lead = Decimal(text.strip()).adjusted()
        except InvalidOperation:
            return printed_unit(text)
        return min(float(10.0 ** (lead - self.significant + 1)), printed_unit(text))


def retime(
    t: FloatArray, texts: Sequence[str] | None, resolution: Resolution | None = None
) -> Retimed:
    """Times that increase strictly, each within its printed rounding interval.

    Parameters
    ----------
    t : ndarray, shape (N,)
        The printed times (s), finite. Not modified.
    texts : sequence of str, length N, or None
        The times as printed (their resolution is read from the digits); None:
        a repeated or decreasing time is refused (nothing to tell its resolution).
    resolution : Resolution, optional
        How the stamps were printed; default told from ``texts``.

    Returns
    -------
    Retimed

    Raises
    ------
    TimeStepError
        At the first sample where no increasing time line within the rounding exists.
    """
    t = np.asarray(t, dtype=float)
    n = len(t)
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size == 0:
        return Retimed(t=t.copy(), changed=0, clusters=0, max_shift=0.0)
    if texts is None:
        raise TimeStepError(int(bad[0]) + 1, 0.0)
    res = resolution if resolution is not None else Resolution.from_texts(texts)
    s = t.copy()
    # Clusters: runs of consecutive bad steps; step k joins samples k and k + 1.
    breaks = np.flatnonzero(np.diff(bad) > 1)
    starts = np.concatenate(([bad[0]], bad[breaks + 1]))
    ends = np.concatenate((bad[breaks], [bad[-1]])) + 1  # last sample of each cluster
    for a, b in zip(starts.tolist(), ends.tolist(), strict=True):
        idx = range(a, b + 1)
        half = np.array([res.unit(texts[i]) / 2 for i in idx])
        lower = t[a : b + 1] - half
        upper = t[a : b + 1] + half
        left = s[a - 1] if a > 0 else -np.inf
        right = t[b + 1] if b + 1 < n else np.inf
        lo = np.maximum.accumulate(np.maximum(lower, left))
        hi = np.minimum.accumulate(np.minimum(upper, right)[::-1])[::-1]
        # Empty (or, to the float arithmetic, a point): no increasing time line there.
        if np.any(hi - lo <= _EMPTY * half):
            # Name the step back that the rounding cannot explain (else the first one).
            gap = (t[a:b] - half[:-1]) - (t[a + 1 : b + 1] + half[1:])  # >= 0: no overlap
            beyond = np.flatnonzero(gap >= -_EMPTY * half[:-1])
            k = (
                a + int(beyond[0])
                if beyond.size
                else a + int(np.argmax(np.diff(t[a : b + 1]) <= 0))
            )
            raise TimeStepError(k + 1, float(2 * half[k + 1 - a]))
        w = np.arange(1, b - a + 2) / (b - a + 2)
        s[a : b + 1] = np.clip(lo + w * (hi - lo), lower, upper)
        around = s[max(a - 1, 0) : b + 2]
        if np.any(np.diff(around) <= 0):
            # The rounding interval is below the float resolution (a number printed in
            # full precision repeats): a true repeat, which no re-timing can mend.
            raise TimeStepError(a + 1, float(2 * half[1]))
    changed = int(np.count_nonzero(s != t))
    return Retimed(
        t=s, changed=changed, clusters=len(starts), max_shift=float(np.max(np.abs(s - t)))
    )
