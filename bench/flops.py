"""Matmul FLOPs of a JAX function with loops counted as often as they run.

XLA's `cost_analysis()` counts the body of a `lax.scan` / `while` once, not times its trip count,
so a scan of 100 matmuls reports the FLOPs of one. `matmul_flops` walks the function's jaxpr
instead: every `dot_general` and `conv_general_dilated` costs 2 x (output elements) x (contracted
elements), a `scan` body is multiplied by its length, a `cond` costs its most expensive branch, and
calls (`pjit`, custom derivatives, remat, shard_map) are entered. A `while` loop has no static trip
count: its body is counted once and the result says so (`FlopCount.while_loops`).

Elementwise work (activations, softmax, LayerNorm) is not counted: this is the matrix units' work,
the number to hold against the card's dense matmul peak.
"""

from __future__ import annotations

import dataclasses
import math

import jax
from jax.extend import core as jex_core


@dataclasses.dataclass(frozen=True)
class FlopCount:
    flops: float  # matmul + conv FLOPs, loops multiplied by their trip counts
    while_loops: int  # while loops met, each body counted once (their trip counts are not static)


def _sub_jaxprs(params: dict):
    for v in params.values():
        items = v if isinstance(v, tuple | list) else (v,)
        for x in items:
            if isinstance(x, jex_core.ClosedJaxpr):
                yield x.jaxpr
            elif isinstance(x, jex_core.Jaxpr):
                yield x


def _dot_flops(eqn) -> float:
    (lhs_contract, _), _ = eqn.params["dimension_numbers"]
    lhs = eqn.invars[0].aval.shape
    out = eqn.outvars[0].aval.shape
    return 2.0 * math.prod(out) * math.prod(lhs[i] for i in lhs_contract)


def _conv_flops(eqn) -> float:
    rhs = eqn.invars[1].aval.shape
    out = eqn.outvars[0].aval.shape
    spec = eqn.params["dimension_numbers"].rhs_spec  # (out feature, in feature, *spatial)
    # The kernel's input-feature dim is already per group, so this is exact for grouped convs too.
    per_output = math.prod(rhs[d] for d in spec[1:])
    return 2.0 * math.prod(out) * per_output


def _count(jaxpr) -> tuple[float, int]:
    total, whiles = 0.0, 0
    for eqn in jaxpr.eqns:
        name = eqn.primitive.name
        if name == "dot_general":
            total += _dot_flops(eqn)
        elif name == "conv_general_dilated":
            total += _conv_flops(eqn)
        elif name == "scan":
            f, w = _count(eqn.params["jaxpr"].jaxpr)
            total += eqn.params["length"] * f
            whiles += w
        elif name == "while":
            f, w = _count(eqn.params["body_jaxpr"].jaxpr)
            c, wc = _count(eqn.params["cond_jaxpr"].jaxpr)
            total += f + c
            whiles += 1 + w + wc
        elif name == "cond":
            counts = [_count(b.jaxpr) for b in eqn.params["branches"]]
            total += max(c[0] for c in counts)
            whiles += max(c[1] for c in counts)
        else:
            for sub in _sub_jaxprs(eqn.params):
                f, w = _count(sub)
                total += f
                whiles += w
    return total, whiles


def matmul_flops(fn, *args, **kwargs) -> FlopCount:
    """Matmul FLOPs of one call of fn(*args, **kwargs) (traced, not run)."""
    closed = jax.make_jaxpr(fn)(*args, **kwargs)
    flops, whiles = _count(closed.jaxpr)
    return FlopCount(flops, whiles)
