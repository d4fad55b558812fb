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

import collections
import dataclasses
import math
import re

import jax
from jax.extend import core as jex_core

# The RSSM learner's named scopes (elvis_mjx/agents/learner.py, rssm.py, actor_critic.py), most
# specific first: an op belongs to the first one its scope names.
LEARNER_PARTS = (
    "encoder",
    "observe",
    "decoder",
    "world_model",
    "imagine",
    "lambda_return",
    "actor",
    "critics",
    "optimizer",
)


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


def matmul_flops(fn, *args, **kwargs) -> FlopCount:
    """Matmul FLOPs of one call of fn(*args, **kwargs) (traced, not run)."""
    closed = jax.make_jaxpr(fn)(*args, **kwargs)
    out: collections.Counter = collections.Counter()
    whiles = _count_parts(closed.jaxpr, (), ("other", False), 1.0, out)
    return FlopCount(sum(out.values()), whiles)


def _part(eqn, parts: tuple[str, ...], outer: tuple[str, bool]) -> tuple[str, bool]:
    """(part, backward) of an eqn: the first of `parts` its name stack names (a scope appears as
    `encoder`, `jvp(world_model)` or `transpose(jvp(world_model))`), else the enclosing eqn's; it
    is backward if a `transpose` is in its stack or around it. Scan bodies carry stacks relative
    to their scan, hence the enclosing eqn's part."""
    stack = str(eqn.source_info.name_stack)
    tokens = set(re.findall(r"\w+", stack))
    part = next((q for q in parts if q in tokens), outer[0])
    return part, outer[1] or "transpose" in tokens


def _count_parts(jaxpr, parts, outer: tuple[str, bool], scale: float, out: collections.Counter) -> int:
    """Adds the jaxpr's matmul FLOPs (times `scale`, its loops' trip counts) to `out` by part label;
    returns the while loops met (their bodies count once: no static trip count)."""
    whiles = 0
    for eqn in jaxpr.eqns:
        where = _part(eqn, parts, outer)
        label = where[0] + ("/bwd" if where[1] else "")
        name = eqn.primitive.name
        if name == "dot_general":
            out[label] += scale * _dot_flops(eqn)
        elif name == "conv_general_dilated":
            out[label] += scale * _conv_flops(eqn)
        elif name == "scan":
            whiles += _count_parts(eqn.params["jaxpr"].jaxpr, parts, where, scale * eqn.params["length"], out)
        elif name == "while":
            whiles += 1 + _count_parts(eqn.params["body_jaxpr"].jaxpr, parts, where, scale, out)
            whiles += _count_parts(eqn.params["cond_jaxpr"].jaxpr, parts, where, scale, out)
        elif name == "cond":  # the most expensive branch
            branches = [collections.Counter() for _ in eqn.params["branches"]]
            w = [
                _count_parts(b.jaxpr, parts, where, scale, c)
                for b, c in zip(eqn.params["branches"], branches, strict=True)
            ]
            out.update(max(branches, key=lambda c: sum(c.values())))
            whiles += max(w)
        else:
            whiles += sum(_count_parts(sub, parts, where, scale, out) for sub in _sub_jaxprs(eqn.params))
    return whiles


def flops_by_part(fn, *args, parts: tuple[str, ...] = (), **kwargs) -> dict[str, float]:
    """matmul_flops of one call split by named scope (`jax.named_scope`): each op counts for the
    first of `parts` its scope names (most specific first; "PART/bwd" for the backward pass), an op
    in none of them for its enclosing loop's part, else "other". The parts sum to matmul_flops."""
    closed = jax.make_jaxpr(fn)(*args, **kwargs)
    out: collections.Counter = collections.Counter()
    _count_parts(closed.jaxpr, tuple(parts), ("other", False), 1.0, out)
    return dict(out)
