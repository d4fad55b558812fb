"""The networks' own layers against what they stand for: the decoder's upsampling layer against
flax's transposed convolution, the matrix-product convolution against flax's, the block GRU against
DreamerV3's blockgru as a loop over its blocks."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import linen as nn

from elvis_mjx.model.networks import (
    BlockGRU,
    BlockLinear,
    Conv,
    Decoder,
    DreamerV3Decoder,
    Encoder,
    LayerNormGRU,
    TwoHot,
    UpConv,
    make_norm,
)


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


@pytest.mark.parametrize(
    "shape, features, bias, kernel",
    [((3, 4, 6, 7), 5, False, 4), ((2, 5, 5, 3), 3, True, 4), ((3, 4, 6, 7), 5, False, 5), ((2, 5, 5, 3), 3, True, 5)],
)
def test_upconv_is_conv_transpose_forward_and_gradients(shape, features, bias, kernel):
    ref = nn.ConvTranspose(features, (kernel, kernel), strides=(2, 2), padding="SAME", use_bias=bias)
    new = UpConv(features, use_bias=bias, kernel=kernel)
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


@pytest.mark.parametrize(
    "kernel, stride, padding, side",
    [(4, 2, "SAME", 16), (4, 2, "SAME", 15), (3, 1, "SAME", 7), (5, 2, "VALID", 13), (5, 1, "SAME", 8)],
)
def test_matmul_convolution_is_flax_conv_forward_and_gradients(kernel, stride, padding, side):
    """Conv in either form is nn.Conv: the same parameters, outputs and gradients."""
    x = jax.random.normal(jax.random.PRNGKey(side), (2, side, side, 3))
    ref = nn.Conv(5, (kernel, kernel), strides=stride, padding=padding)
    params = ref.init(jax.random.PRNGKey(1), x)
    params = {"params": {**params["params"], "bias": jax.random.normal(jax.random.PRNGKey(2), (5,))}}
    with jax.default_matmul_precision("highest"):
        want = ref.apply(params, x)
        cot = jax.random.normal(jax.random.PRNGKey(3), want.shape)
        g_want = _grads(ref.apply, x, params, cot)
        for form in ("xla", "matmul"):
            new = Conv(5, kernel, stride, padding, form=form)
            assert jax.tree.map(jnp.shape, new.init(jax.random.PRNGKey(1), x)) == jax.tree.map(jnp.shape, params)
            got, g_got = new.apply(params, x), _grads(new.apply, x, params, cot)
            np.testing.assert_allclose(np.asarray(got), np.asarray(want), rtol=1e-5, atol=1e-5)
            for a, b in zip(jax.tree.leaves(g_got), jax.tree.leaves(g_want), strict=True):
                np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-4, atol=1e-4)


def _layer_norm(x, p):
    mean, var = x.mean(-1, keepdims=True), x.var(-1, keepdims=True)
    return (x - mean) / np.sqrt(var + 1e-6) * p["scale"] + p["bias"]


def _silu(x):
    return x / (1 + np.exp(-x))


DIMS = ("NHWC", "HWIO", "NHWC")


@pytest.mark.parametrize("conv", ["xla", "matmul"])
def test_dreamerv3_cnn_is_its_simple_cnn_written_out(conv):
    """wm.cnn dreamerv3 against DreamerV3's `simple` CNN at 2411f7d written out with lax's
    convolutions and the modules' parameters: 5 x 5 convolutions to depth x 1, 2, 3, 4, 4 (the first
    at stride 1), each through LayerNorm and SiLU; back, the first image with block g of the
    memory's layer in channels [g c, (g + 1) c) (einops '(g h w c) -> h w (g c)') plus the latent's
    two layers, 4 `lax.conv_transpose`s at stride 2, a stride-1 convolution, a sigmoid."""
    depth, side, deter, hidden, blocks, latent = 4, 32, 64, 16, 8, 24
    obs = jax.random.randint(jax.random.PRNGKey(0), (3, side, side, 3), 0, 255).astype(jnp.uint8)
    enc = Encoder(depth, conv=conv, cnn="dreamerv3")
    pe = enc.init(jax.random.PRNGKey(1), obs)["params"]
    with jax.default_matmul_precision("highest"):
        x = np.asarray(obs, np.float32) / 255.0 - 0.5
        for i, mult in enumerate((1, 2, 3, 4, 4)):
            stride = 1 if i == 0 else 2
            x = np.asarray(
                jax.lax.conv_general_dilated(
                    x, pe[f"Conv_{i}"]["kernel"], (stride,) * 2, "SAME", dimension_numbers=DIMS
                )
            )
            assert x.shape[1] == side // 2**i and x.shape[-1] == depth * mult
            x = _silu(_layer_norm(x, pe[f"LayerNorm_{i}"]))
        assert x.shape[1:] == (side // 16, side // 16, 4 * depth)
        got = np.asarray(enc.apply({"params": pe}, obs))
    np.testing.assert_allclose(got, x.reshape(3, -1), rtol=1e-4, atol=1e-5)

    feat = jax.random.normal(jax.random.PRNGKey(2), (3, deter + latent))
    dec = DreamerV3Decoder(depth, side, deter, hidden, blocks, conv=conv)
    pd = dec.init(jax.random.PRNGKey(3), feat)["params"]
    f = np.asarray(feat, np.float64)
    base, top = side // 16, 4 * depth
    per = top // blocks
    block = pd["BlockLinear_0"]
    x0 = np.zeros((3, base, base, top))
    for g in range(blocks):
        part = f[:, g * deter // blocks : (g + 1) * deter // blocks] @ np.asarray(block["kernel"][g], np.float64)
        part = part + np.asarray(block["bias"]).reshape(blocks, -1)[g]
        x0[..., g * per : (g + 1) * per] = part.reshape(3, base, base, per)
    dense = lambda x, p: x @ np.asarray(p["kernel"], np.float64) + np.asarray(p["bias"])  # noqa: E731
    x1 = _silu(_layer_norm(dense(f[:, deter:], pd["Dense_0"]), pd["LayerNorm_0"]))
    x = _silu(_layer_norm(x0 + dense(x1, pd["Dense_1"]).reshape(3, base, base, top), pd["LayerNorm_1"]))
    with jax.default_matmul_precision("highest"):
        for i, mult in enumerate((4, 3, 2, 1)):
            x = np.asarray(
                jax.lax.conv_transpose(
                    jnp.float32(x), pd[f"UpConv_{i}"]["kernel"], (2, 2), "SAME", dimension_numbers=DIMS
                )
            )
            assert x.shape[-1] == depth * mult and x.shape[1] == base * 2 ** (i + 1)
            x = _silu(_layer_norm(x, pd[f"LayerNorm_{i + 2}"]))
        out = pd["Conv_0"]
        x = np.asarray(
            jax.lax.conv_general_dilated(jnp.float32(x), out["kernel"], (1, 1), "SAME", dimension_numbers=DIMS)
        )
        want = 1 / (1 + np.exp(-(x + np.asarray(out["bias"])))) - 0.5
        got = np.asarray(dec.apply({"params": pd}, feat))
    assert got.shape == (3, side, side, 3)
    np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-5)
    # DreamerV3's size12m: a 4 x 4 x 64 code from 64 x 64 frames at depth 16.
    frame = jax.ShapeDtypeStruct((1, 64, 64, 3), jnp.uint8)
    big = jax.eval_shape(lambda o: Encoder(16, cnn="dreamerv3").init_with_output(jax.random.PRNGKey(0), o)[0], frame)
    assert big.shape == (1, 1024)


def test_rms_norm_is_dreamerv3s_and_the_dreamerv3_agent_has_no_other():
    """make_norm("rms") is DreamerV3's rms Norm: x * rsqrt(mean(x²) + 1e-4) * scale; --agent
    dreamerv3 at size12m holds it in every layer (no LayerNorm parameters anywhere)."""
    from elvis_mjx.agents.learner import configs, make_learner
    from elvis_mjx.presets import make_config

    x = 3.0 * jax.random.normal(jax.random.PRNGKey(0), (4, 7))
    norm = make_norm("rms", jnp.float32)
    scale = jax.random.normal(jax.random.PRNGKey(1), (7,))
    got = norm.apply({"params": {"scale": scale}}, x)
    want = np.asarray(x) / np.sqrt(np.mean(np.asarray(x) ** 2, -1, keepdims=True) + 1e-4) * np.asarray(scale)
    np.testing.assert_allclose(np.asarray(got), want, rtol=1e-5)
    assert set(norm.init(jax.random.PRNGKey(0), x)["params"]) == {"scale"}  # no offset
    wm, ac, _ = configs(make_config("default,size12m", agent="dreamerv3"), 1, 500, 64)
    assert (wm.norm, ac.norm, wm.cnn) == ("rms", "rms", "dreamerv3")
    params = jax.eval_shape(make_learner(wm, ac).init, jax.random.PRNGKey(0)).params
    names = {k.key for path, _ in jax.tree_util.tree_flatten_with_path(params)[0] for k in path if hasattr(k, "key")}
    assert any(n.startswith("RMSNorm") or n.endswith("_norm") for n in names)
    assert not any(n.startswith("LayerNorm") for n in names), sorted(n for n in names if "Norm" in n)


def _group_counts(fn, *args) -> list[int]:
    text = jax.jit(fn).lower(*args).as_text()
    return [
        int(line.split("feature_group_count = ")[1].split()[0])
        for line in text.splitlines()
        if "feature_group_count" in line
    ]


def test_per_seed_kernels_stay_dense_in_the_matmul_form():
    """vmapped over per-seed kernels, the gradient of the encoder and decoder holds no grouped
    convolution in the matmul form (no convolution at all); XLA's form becomes grouped ones, so the
    check can fail."""
    obs = jnp.zeros((3, 32, 32, 3), jnp.uint8)
    for form, grouped in (("matmul", False), ("xla", True)):
        enc, dec = Encoder(4, conv=form), Decoder(4, 32, conv=form)
        keys = jax.random.split(jax.random.PRNGKey(0), 2)
        p_enc = jax.vmap(lambda k, e=enc: e.init(k, obs))(keys)
        feat = enc.apply(jax.tree.map(lambda x: x[0], p_enc), obs)
        p_dec = jax.vmap(lambda k, d=dec, f=feat: d.init(k, f))(keys)

        def loss(pe, pd, e=enc, d=dec):
            return jnp.sum(d.apply(pd, e.apply(pe, obs)) ** 2)

        counts = _group_counts(jax.vmap(jax.grad(loss, (0, 1))), p_enc, p_dec)
        assert any(c > 1 for c in counts) == grouped, (form, counts)


def _layer_norm(x, p, eps=1e-6):
    x = (x - x.mean(-1, keepdims=True)) / np.sqrt(x.var(-1, keepdims=True) + eps)
    return x * np.asarray(p["scale"], np.float64) + np.asarray(p["bias"], np.float64)


def test_block_gru_is_dreamerv3s_blockgru_as_a_loop_over_its_blocks():
    """BlockGRU against DreamerV3's blockgru (dreamerv3 2411f7d, nets.py RSSM._gru) written as a
    numpy loop over the blocks: the memory, the latent and the action each through Dense -> LayerNorm
    -> SiLU; block b reads [h_b, the three features] through its own hidden kernel (LayerNorm over
    all blocks' outputs, SiLU) and its own gate kernel, and its gates update h_b alone. Random
    parameters (not the initial ones), so that every norm's scale and offset enter."""
    size, hidden, blocks, n_z, n_a, n = 12, 5, 3, 7, 2, 4
    keys = jax.random.split(jax.random.PRNGKey(0), 4)
    h, z, a = (jax.random.normal(k, (n, m)) for k, m in zip(keys[:3], (size, n_z, n_a), strict=True))
    gru = BlockGRU(size, hidden, blocks)
    params = gru.init(keys[3], h, z, a)["params"]
    leaves, tree = jax.tree.flatten(params)
    params = jax.tree.unflatten(
        tree, [x + 0.3 * jax.random.normal(jax.random.PRNGKey(i), x.shape) for i, x in enumerate(leaves)]
    )
    with jax.default_matmul_precision("highest"):
        got = np.asarray(gru.apply({"params": params}, h, z, a))
    p = jax.tree.map(lambda x: np.asarray(x, np.float64), params)
    silu = lambda v: v / (1 + np.exp(-v))
    sig = lambda v: 1 / (1 + np.exp(-v))
    hs = np.asarray(h, np.float64)
    shared = np.concatenate(
        [
            silu(_layer_norm(np.asarray(v, np.float64) @ p[k]["kernel"], p[k + "_norm"]))
            for k, v in (("in_deter", h), ("in_stoch", z), ("in_action", a))
        ],
        1,
    )
    d = size // blocks
    hid = np.concatenate(
        [np.concatenate([hs[:, b * d : (b + 1) * d], shared], 1) @ p["hidden"]["kernel"][b] for b in range(blocks)], 1
    )
    hid = silu(_layer_norm(hid + p["hidden"]["bias"], p["hidden_norm"]))
    want = np.zeros_like(hs)
    for b in range(blocks):
        parts = hid[:, b * d : (b + 1) * d] @ p["gates"]["kernel"][b] + p["gates"]["bias"][3 * b * d : 3 * (b + 1) * d]
        reset, cand, update = (parts[:, i * d : (i + 1) * d] for i in range(3))
        cand, update = np.tanh(sig(reset) * cand), sig(update - 1)
        want[:, b * d : (b + 1) * d] = update * cand + (1 - update) * hs[:, b * d : (b + 1) * d]
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-5)


def test_block_layers_start_at_the_whole_inputs_fan_in():
    """DreamerV3's BlockLinear (block_fans false) draws each block's kernel with the whole input's
    fan-in: std 1 / sqrt(inputs), not 1 / sqrt(inputs / groups)."""
    x = jnp.zeros((1, 512))
    kernel = np.asarray(BlockLinear(256, 8).init(jax.random.PRNGKey(0), x)["params"]["kernel"])
    assert kernel.shape == (8, 64, 32)
    assert abs(kernel.std() * np.sqrt(512) - 1) < 0.1, kernel.std() * np.sqrt(512)


def test_the_dense_gru_keeps_its_parameters():
    """The reference's GRU (wm.blocks 1): one Dense kernel over [input, memory], then one LayerNorm."""
    x, h = jnp.zeros((2, 5)), jnp.zeros((2, 12))
    shapes = jax.tree.map(jnp.shape, LayerNormGRU(12).init(jax.random.PRNGKey(2), x, h))["params"]
    assert shapes == {"Dense_0": {"kernel": (17, 36)}, "LayerNorm_0": {"scale": (36,), "bias": (36,)}}


def test_two_hot_in_raw_space_is_dreamerv3s_symexp_twohot():
    """DreamerV3's symexp_twohot: bins symexp(linspace(-20, 20, 255)), a value linear between its two
    neighbouring bins, the mean of the raw bins (paired from the middle out: uniform logits decode to
    exactly 0). The symlog form decodes a 50/50 {0, 1} prediction to symexp(symlog(1) / 2) = 0.414."""
    raw, log = TwoHot(255, 20.0, "raw"), TwoHot(255, 20.0, "symlog")
    bins = np.sign(np.linspace(-20, 20, 255)) * np.expm1(np.abs(np.linspace(-20, 20, 255)))
    np.testing.assert_allclose(np.asarray(raw.bins), bins, rtol=1e-6)
    x = jnp.asarray([-300.0, -1.3, 0.0, 0.27, 1.0, 5.5, 1234.0])
    t = raw.target(x)
    np.testing.assert_allclose(np.asarray(t.sum(-1)), 1.0, rtol=1e-6)
    np.testing.assert_allclose(np.asarray(t @ raw.bins), np.asarray(x), rtol=1e-5)  # linear in raw space
    assert int((np.asarray(t) > 0).sum(-1).max()) <= 2
    assert float(raw.mean(jnp.zeros((255,)))) == 0.0
    half = jnp.log(0.5 * (raw.target(jnp.asarray(0.0)) + raw.target(jnp.asarray(1.0))) + 1e-30)
    np.testing.assert_allclose(float(raw.mean(half)), 0.5, rtol=1e-4)
    half = jnp.log(0.5 * (log.target(jnp.asarray(0.0)) + log.target(jnp.asarray(1.0))) + 1e-30)
    np.testing.assert_allclose(float(log.mean(half)), np.expm1(np.log1p(1.0) / 2), rtol=1e-4)
    with pytest.raises(ValueError, match="two-hot space"):
        TwoHot(255, 20.0, "linear")
