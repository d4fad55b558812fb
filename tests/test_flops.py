"""The trip-count-aware FLOP counter against exact counts (bench/flops.py)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import linen as nn

from bench.common import xla_flops
from bench.flops import matmul_flops


def test_scan_of_matmuls_counts_every_iteration():
    a, b = jnp.ones((64, 128)), jnp.ones((100, 128, 32))

    def f(a, b):
        return jax.lax.scan(lambda c, w: (c + jnp.sum(a @ w), None), 0.0, b)[0]

    exact = 100 * 2 * 64 * 128 * 32
    assert matmul_flops(f, a, b).flops == exact
    # XLA's cost analysis counts the body once: the reason for this counter.
    assert xla_flops(f, a, b) < exact / 10


def test_nested_scans_vmap_grad_and_cond():
    w = jnp.ones((16, 8))

    def inner(x):  # x [5, 16]: a 3-step scan of x @ w
        return jax.lax.scan(lambda c, _: (c + jnp.sum(x @ w), None), 0.0, None, length=3)[0]

    def outer(xs):  # 4 iterations of vmap over 7 of inner
        return jax.lax.scan(lambda c, x: (c + jnp.sum(jax.vmap(inner)(x)), None), 0.0, xs)[0]

    xs = jnp.ones((4, 7, 5, 16))
    assert matmul_flops(outer, xs).flops == 4 * 3 * 7 * 2 * 5 * 16 * 8
    # Gradient of one matmul wrt both operands: forward + two transposed products = 3x.
    g = jax.grad(lambda x, w: jnp.sum(x @ w), argnums=(0, 1))
    assert matmul_flops(g, jnp.ones((5, 16)), w).flops == 3 * 2 * 5 * 16 * 8
    # cond: the larger branch.
    c = lambda p, x: jax.lax.cond(p, lambda: jnp.sum(x @ w), lambda: jnp.sum(x))
    assert matmul_flops(c, True, jnp.ones((5, 16))).flops == 2 * 5 * 16 * 8


def test_conv_and_loop_free_function_match_xla():
    conv = nn.Conv(12, (3, 3), strides=2, padding="VALID", use_bias=False)
    x = jnp.ones((2, 17, 17, 5))
    params = conv.init(jax.random.PRNGKey(0), x)
    f = lambda p, x: conv.apply(p, x)
    out = f(params, x).shape  # [2, 8, 8, 12]
    exact = 2 * np.prod(out) * 3 * 3 * 5
    assert matmul_flops(f, params, x).flops == exact
    np.testing.assert_allclose(xla_flops(f, params, x), exact, rtol=0.05)
    dense = lambda a, b: jnp.tanh(a @ b)
    a, b = jnp.ones((32, 64)), jnp.ones((64, 48))
    assert matmul_flops(dense, a, b).flops == 2 * 32 * 64 * 48


def test_while_loops_are_flagged():
    f = lambda x: jax.lax.while_loop(lambda c: c[1] < 10, lambda c: (c[0] @ c[0], c[1] + 1), (x, 0))[0]
    count = matmul_flops(f, jnp.ones((8, 8)))
    assert count.while_loops == 1 and count.flops == 2 * 8 * 8 * 8


def test_flops_split_by_named_scope_forward_and_backward():
    from bench.flops import flops_by_part

    def f(w, x):  # x [2, 4], w [4, 4]
        with jax.named_scope("world_model"):
            with jax.named_scope("encoder"):
                h = jnp.tanh(x @ w)
            with jax.named_scope("observe"):
                h = jax.lax.scan(lambda c, _: (jnp.tanh(c @ w), None), h, None, length=3)[0]
        with jax.named_scope("critics"):
            return jnp.sum(h @ w)

    one = 2 * 2 * 4 * 4  # one [2, 4] @ [4, 4]
    w, x = jnp.ones((4, 4)), jnp.ones((2, 4))
    parts = ("encoder", "observe", "world_model", "critics")
    assert flops_by_part(f, w, x, parts=parts) == {"encoder": one, "observe": 3 * one, "critics": one}
    grads = jax.grad(f, argnums=(0, 1))
    got = flops_by_part(grads, w, x, parts=parts)
    # Backward: two products per forward one (w.r.t. both operands); the encoder's input x is
    # an argument too, so all four matmuls have both.
    assert got == {
        "encoder": one,
        "observe": 3 * one,
        "critics": one,
        "encoder/bwd": 2 * one,
        "observe/bwd": 3 * 2 * one,
        "critics/bwd": 2 * one,
    }
    assert sum(got.values()) == matmul_flops(grads, w, x).flops
