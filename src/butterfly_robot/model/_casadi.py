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
    outs = list(outputs)
    if outs and all(isinstance(o, ca.SX) for o in outs):
        # One elimination over all outputs, so that the outputs share their common
        # terms too (the plant's forces and position share its geometry: 746 -> 376
        # instructions). Merging equal terms changes no result: each is the same
        # operation on the same operands.
        joint = ca.cse(ca.vertcat(*[ca.vec(o) for o in outs]))
        parts, k = [], 0
        for o in outs:
            n = o.numel()
            parts.append(ca.reshape(joint[k : k + n], o.size1(), o.size2()))
            k += n
        outs = parts
    return ca.Function(name, list(inputs), outs)
