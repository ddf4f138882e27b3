"""One place where CasADi functions are built."""

from __future__ import annotations

from collections.abc import Sequence

import casadi as ca

__all__ = ["sx_function"]


def sx_function(name: str, inputs: Sequence[ca.SX], outputs: Sequence[ca.SX]) -> ca.Function:
    """A CasADi function with common subexpressions eliminated.

    The expressions built by automatic differentiation repeat the same subterms many
    times; eliminating them cuts the instructions of the model's functions by 3 to 4
    times (937 -> 265 for the integral-of-motion integrand).
    """
    outs = [ca.cse(o) if isinstance(o, ca.SX) else o for o in outputs]
    return ca.Function(name, list(inputs), outs)
