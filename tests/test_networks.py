"""The decoder's upsampling layer against flax's transposed convolution, which it replaces."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import linen as nn

from elvis_mjx.model.networks import Decoder, UpConv


class TransposedDecoder(nn.Module):
    """The decoder as it was written with nn.ConvTranspose: the reference for parameters and outputs."""

    depth: int
    image_size: int

    @nn.compact
    def __call__(self, feat):
        base = self.image_size // 16
        x = nn.Dense(base * base * self.depth * 8)(feat.reshape(-1, feat.shape[-1]))
        x = x.reshape(-1, base, base, self.depth * 8)
        for mult in (4, 2, 1):
            x = nn.ConvTranspose(self.depth * mult, (4, 4), strides=(2, 2), padding="SAME", use_bias=False)(x)
            x = nn.silu(nn.LayerNorm()(x))
        x = nn.ConvTranspose(3, (4, 4), strides=(2, 2), padding="SAME")(x)
        return x.reshape(feat.shape[:-1] + x.shape[1:])


def _grads(fn, x, params, cot):
    return jax.grad(lambda x, p: jnp.sum(fn(p, x) * cot), (0, 1))(x, params)


@pytest.mark.parametrize("shape, features, bias", [((3, 4, 6, 7), 5, False), ((2, 5, 5, 3), 3, True)])
def test_upconv_is_conv_transpose_forward_and_gradients(shape, features, bias):
    ref = nn.ConvTranspose(features, (4, 4), strides=(2, 2), padding="SAME", use_bias=bias)
    new = UpConv(features, use_bias=bias)
    kx, kp, kb, kc = jax.random.split(jax.random.PRNGKey(shape[1]), 4)
    x = jax.random.normal(kx, shape)
    params = ref.init(kp, x)
    if bias:  # a bias of zeros would not test it
        params = {"params": {**params["params"], "bias": jax.random.normal(kb, (features,))}}
    assert jax.tree.map(jnp.shape, new.init(kp, x)) == jax.tree.map(jnp.shape, params)
    with jax.default_matmul_precision("highest"):
        want, got = ref.apply(params, x), new.apply(params, x)
        assert got.shape == (shape[0], 2 * shape[1], 2 * shape[2], features)
        cot = jax.random.normal(kc, want.shape)
        g_want, g_got = _grads(ref.apply, x, params, cot), _grads(new.apply, x, params, cot)
    rel = lambda a, b: float(jnp.linalg.norm(a - b) / jnp.linalg.norm(b))
    assert rel(got, want) < 1e-6
    for a, b in zip(jax.tree.leaves(g_got), jax.tree.leaves(g_want), strict=True):
        assert rel(a, b) < 1e-6


def _lhs_dilations(fn, *args) -> set[str]:
    text = jax.jit(fn).lower(*args).as_text()
    return {line.split("lhs_dilate = ")[1].split("]")[0] + "]" for line in text.splitlines() if "lhs_dilate" in line}


def test_upconv_gradients_have_no_dilated_input():
    """Every convolution of UpConv's forward and backward is over an undilated input; the transposed
    convolution's are not (the check itself can fail)."""
    x = jnp.ones((2, 4, 4, 6))
    for module, dilated in ((UpConv(5), False), (nn.ConvTranspose(5, (4, 4), strides=(2, 2), padding="SAME"), True)):
        params = module.init(jax.random.PRNGKey(0), x)
        loss = lambda p, x, m=module: jnp.sum(m.apply(p, x) ** 2)
        found = _lhs_dilations(jax.grad(loss, (0, 1)), params, x)
        assert ("[2, 2]" in found) == dilated, (module, found)


def test_decoder_has_the_transposed_decoders_parameters_and_function():
    feat = jax.random.normal(jax.random.PRNGKey(1), (2, 3, 24))
    ref, new = TransposedDecoder(depth=4, image_size=32), Decoder(depth=4, image_size=32)
    p_ref, p_new = ref.init(jax.random.PRNGKey(2), feat), new.init(jax.random.PRNGKey(2), feat)
    same = jax.tree.map(lambda a, b: a.shape == b.shape and bool(jnp.array_equal(a, b)), p_ref, p_new)
    assert all(jax.tree.leaves(same))
    with jax.default_matmul_precision("highest"):
        want, got = ref.apply(p_ref, feat), new.apply(p_new, feat)
    assert got.shape == (2, 3, 32, 32, 3)
    np.testing.assert_allclose(np.asarray(got), np.asarray(want), rtol=1e-5, atol=1e-5)
