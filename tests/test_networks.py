"""Shapes and layer structure of f, g, Q, mu (paper Fig. 3)."""

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cmc_jax import config, networks
from cmc_jax.config import ConfigError
from cmc_jax.networks import (
    ConvDecoder,
    ConvEncoder,
    PackedConv,
    StateEncoder,
    UpsampleConv,
    conv_output_sizes,
    decoder_strides,
    make_networks,
    param_count,
    space_to_depth,
)

KEY = jax.random.PRNGKey(0)


def _abstract_autoencoder(cfg, hw):
    nets = make_networks(cfg, (*hw, 3), action_size=3)
    obs = jax.ShapeDtypeStruct((2, *hw, 3), jnp.uint8)
    enc = jax.eval_shape(nets.encoder.init, KEY, obs)
    phi = jax.eval_shape(nets.encoder.apply, enc, obs)
    dec = jax.eval_shape(nets.decoder.init, KEY, phi)
    recon = jax.eval_shape(nets.decoder.apply, dec, phi)
    return enc, dec, phi, recon


@pytest.mark.parametrize("upsample", config.choices(config.AgentConfig, "decoder_upsample"))
@pytest.mark.parametrize("preset", ["paper", "fast", "ci"])
@pytest.mark.parametrize("hw", [(84, 84), (32, 64), (21, 13)])
def test_reconstruction_has_the_image_shape(preset, hw, upsample):
    cfg = config.replace(config.preset(preset), agent={"decoder_upsample": upsample}).agent
    _, _, phi, recon = _abstract_autoencoder(cfg, hw)
    assert phi.shape == (2, cfg.latent_dim)
    assert recon.shape == (2, *hw, 3)
    assert recon.dtype == jnp.float32


def test_repeat_decoder_matches_a_numpy_reference():
    """dense -> ReLU -> nearest x2 -> 3x3 SAME conv -> crop, written out in numpy (5x5 image)."""
    dec = ConvDecoder((5, 5, 1), (2,), (2,), (), 3, upsample="repeat")
    phi = jax.random.normal(KEY, (2, 4))
    params = dec.init(KEY, phi)
    out = np.asarray(dec.apply(params, phi))
    p = jax.tree.map(np.asarray, params["params"])
    x = np.maximum(np.asarray(phi) @ p["Dense_0"]["kernel"] + p["Dense_0"]["bias"], 0)
    x = x.reshape(2, 3, 3, 2).repeat(2, axis=1).repeat(2, axis=2)  # 3x3 -> 6x6
    xp = np.pad(x, ((0, 0), (1, 1), (1, 1), (0, 0)))
    k, b = p["Conv_0"]["kernel"], p["Conv_0"]["bias"]  # [3, 3, 2, 1]
    ref = np.zeros((2, 6, 6, 1))
    for i in range(6):
        for j in range(6):
            ref[:, i, j] = np.einsum("nhwc,hwco->no", xp[:, i : i + 3, j : j + 3], k) + b
    np.testing.assert_allclose(out, ref[:, :5, :5], rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize(
    "k,s,hw", [(3, 2, (11, 7)), (5, 3, (4, 6)), (4, 2, (5, 6)), (1, 2, (3, 3))]
)
def test_depth_to_space_conv_is_the_upsample_then_conv(k, s, hw):
    """One low-resolution conv with s^2 x the channels, then depth-to-space (UpsampleConv), is
    nearest-neighbour upsampling then a k x k SAME conv: same parameters, values and gradients."""
    x = jax.random.normal(KEY, (2, *hw, 3))
    fast, ref = UpsampleConv(5, k, s), UpsampleConv(5, k, s, materialize=True)
    params = fast.init(KEY, x)
    assert jax.tree.map(jnp.shape, params) == jax.tree.map(jnp.shape, ref.init(KEY, x))
    params = jax.tree.map(lambda p: p + 0.1, params)  # a nonzero bias too
    np.testing.assert_allclose(fast.apply(params, x), ref.apply(params, x), rtol=1e-5, atol=1e-5)
    assert fast.apply(params, x).shape == (2, s * hw[0], s * hw[1], 5)

    def grads(m):
        return jax.grad(lambda p, x: jnp.sum(jnp.sin(m.apply(p, x))), argnums=(0, 1))(params, x)

    for a, b in zip(jax.tree.leaves(grads(fast)), jax.tree.leaves(grads(ref)), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("k,p,hw", [(3, 2, (6, 8)), (3, 4, (8, 4)), (5, 3, (6, 9)), (1, 2, (4, 4))])
def test_packed_conv_is_the_plain_conv(k, p, hw):
    """A stride-1 SAME conv on a map packed by space-to-depth (PackedConv) is nn.Conv's on the
    plain map, packed: same parameters (names, shapes, initial values), values and gradients."""
    x = jax.random.normal(KEY, (2, *hw, 3))
    plain = nn.Conv(5, (k, k), padding="SAME")
    packed = PackedConv(5, k, p)
    xp = space_to_depth(x, p)
    params = plain.init(KEY, x)
    for a, b in zip(jax.tree.leaves(packed.init(KEY, xp)), jax.tree.leaves(params), strict=True):
        np.testing.assert_array_equal(a, b)
    params = jax.tree.map(lambda q: q + 0.1, params)  # a nonzero bias too
    out = packed.apply(params, xp)
    assert out.shape == (2, hw[0] // p, hw[1] // p, p * p * 5)
    np.testing.assert_allclose(out, space_to_depth(plain.apply(params, x), p), rtol=1e-5, atol=1e-5)

    def grads(f):
        return jax.grad(lambda q, x: jnp.sum(jnp.sin(f(q, x))), argnums=(0, 1))(params, x)

    g_plain = grads(plain.apply)
    g_packed = grads(lambda q, x: packed.apply(q, space_to_depth(x, p)))
    for a, b in zip(jax.tree.leaves(g_packed), jax.tree.leaves(g_plain), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize(
    "k,s,pads,hw", [(3, 2, (0, 1), (12, 10)), (3, 2, (1, 1), (11, 11)), (4, 3, (1, 2), (13, 8))]
)
def test_space_to_depth_and_im2col_convs_are_xlas_conv(k, s, pads, hw):
    """conv_s2d (a stride-1 conv of the map packed by s, ceil(k / s) taps) and conv_patches (one
    im2col matmul) are lax's strided conv: values and the gradients of the input and the kernel,
    with SAME's pads of fast's encoder ((0, 1) at 84 -> 42, (1, 1) at 21 -> 11) and a kernel
    that s does not divide, uneven pads and rows the conv never reads (13 x 8, stride 3); and
    conv_s2d with its channels padded to 8 ('padded': 12 -> 16 in, 4 -> 8 out)."""
    x = jax.random.normal(KEY, (2, *hw, 3))
    w = jax.random.normal(jax.random.PRNGKey(1), (k, k, 3, 4))

    def xla(x, w):
        dn = ("NHWC", "HWIO", "NHWC")
        return jax.lax.conv_general_dilated(x, w, (s, s), (pads, pads), dimension_numbers=dn)

    def loss(f):
        return lambda x, w: jnp.sum(jnp.sin(f(x, w)))

    ref, ref_g = xla(x, w), jax.grad(loss(xla), argnums=(0, 1))(x, w)
    padded = lambda x, w, s, pads, dt: networks.conv_in_form(x, w, s, pads, dt, "padded")
    for conv in (networks.conv_s2d, networks.conv_patches, padded):
        f = lambda x, w, conv=conv: conv(x, w, s, (pads, pads), jnp.float32)
        assert f(x, w).shape == ref.shape
        np.testing.assert_allclose(f(x, w), ref, rtol=1e-5, atol=1e-4)
        for a, b in zip(jax.grad(loss(f), argnums=(0, 1))(x, w), ref_g, strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize("hw", [(16, 12), (21, 13)])
def test_conv_forms_and_the_packed_output_conv_are_the_same_autoencoder(hw, monkeypatch):
    """The encoder's strided convs as space-to-depth or im2col convs, the decoder's convs as
    im2col, every conv as pallas_conv's kernels (their biases' gradients XLA's or, with
    pallas_conv.FUSED_BIAS, the default, the kernels') or with its channels padded to 8, and its
    output conv run on the last conv's packed output (pack_output; at 21 x 13 the last
    upsampling crops, so it stays off there) give the xla autoencoder's phi, image and
    gradients from the same parameters."""
    from cmc_jax import pallas_conv

    enc = ConvEncoder((4, 5, 6), (2, 2, 2), 3, 7)
    dec = ConvDecoder((*hw, 3), (4, 5, 6), (2, 2, 2), (5, 4, 4), 3, upsample="repeat")
    obs = jax.random.randint(KEY, (2, *hw, 3), 0, 256).astype(jnp.uint8)
    pe = jax.tree.map(lambda q: q + 0.05, enc.init(KEY, obs))  # nonzero biases
    phi = enc.apply(pe, obs)
    pd = jax.tree.map(lambda q: q + 0.05, dec.init(KEY, phi))

    def out(e, d):
        def run(pe, pd):
            loss = lambda pe, pd: jnp.sum(jnp.sin(d.apply(pd, e.apply(pe, obs))))
            return e.apply(pe, obs), d.apply(pd, phi), jax.grad(loss, argnums=(0, 1))(pe, pd)

        return jax.jit(run)(pe, pd)

    ref = out(enc, dec)
    forms = [(enc.clone(form="s2d"), dec.clone(pack_output=True))]  # the GPU's
    forms += [(enc.clone(form="padded"), dec.clone(form="padded", pack_output=True))]
    if hw[0] % 2:
        forms += [(enc.clone(form="im2col"), dec.clone(form="im2col"))]
    else:  # every conv a Pallas kernel (its interpreter here), the output conv on a packed map
        forms += [(enc.clone(form="pallas"), dec.clone(form="pallas", pack_output=True))] * 2
    for k, (e, d) in enumerate(forms):
        monkeypatch.setattr(pallas_conv, "FUSED_BIAS", k == 3)  # off for the first Pallas pair
        shapes = jax.tree.map(jnp.shape, (jax.eval_shape(e.init, KEY, obs), pe))
        assert shapes[0] == shapes[1]
        shapes = jax.tree.map(jnp.shape, (jax.eval_shape(d.init, KEY, phi), pd))
        assert shapes[0] == shapes[1]
        for a, b in zip(jax.tree.leaves(out(e, d)), jax.tree.leaves(ref), strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-5 * float(jnp.abs(b).max()))


def test_pallas_pair_decoder_is_the_two_convs_bit_for_bit(monkeypatch):
    """pallas_conv.PAIR: the Pallas decoder's last two convs (the packed upsampling conv, its
    ReLU, the packed output conv) as one conv_pair give the same phi, image and gradients, bit
    for bit in fp32 (the same sums in the same order), and the pair is in the traced program
    only when the setting is on. Where the pair does not fit (here: blocks of 16 rows, fewer
    than the first conv's largest shift) the two convs run apart, the same function to rounding
    (the kernels' other sums split into other blocks). UpsampleConv's `defer` refuses a conv it
    cannot defer."""
    from cmc_jax import pallas_conv

    enc = ConvEncoder((4, 5, 6), (2, 2, 2), 3, 7, form="pallas")
    dec = ConvDecoder(
        (16, 12, 3), (4, 5, 6), (2, 2, 2), (5, 4, 4), 3, upsample="repeat", form="pallas"
    )
    dec = dec.clone(pack_output=True)
    obs = jax.random.randint(KEY, (2, 16, 12, 3), 0, 256).astype(jnp.uint8)
    pe = jax.tree.map(lambda q: q + 0.05, enc.init(KEY, obs))
    pd = jax.tree.map(lambda q: q + 0.05, dec.init(KEY, enc.apply(pe, obs)))
    outs = []
    for block, on in ((128, False), (128, True), (16, True)):
        monkeypatch.setattr(pallas_conv, "BLOCK", block)
        monkeypatch.setattr(pallas_conv, "PAIR", on)

        def run(pe, pd):  # a new function each time: traced again, with the settings
            loss = lambda pe, pd: jnp.sum(jnp.sin(dec.apply(pd, enc.apply(pe, obs))))  # noqa: E731
            return dec.apply(pd, enc.apply(pe, obs)), jax.grad(loss, argnums=(0, 1))(pe, pd)

        assert ("_pair" in str(jax.make_jaxpr(run)(pe, pd))) == (on and block == 128)
        outs.append(jax.jit(run)(pe, pd))
    assert float(jnp.abs(outs[0][0]).max()) > 0
    for a, b, c in zip(*map(jax.tree.leaves, outs), strict=True):
        np.testing.assert_array_equal(a, b)
        np.testing.assert_allclose(c, a, rtol=1e-5, atol=1e-5 * float(jnp.abs(a).max()))
    with pytest.raises(ValueError, match="defer"):
        UpsampleConv(4, 3, 2, defer=True).init(KEY, jnp.zeros((1, 4, 4, 2)))


def test_conv_pack_refuses_maps_it_cannot_pack():
    paper = config.paper()
    with pytest.raises(ConfigError, match="divide"):
        make_networks(config.replace(paper, agent={"conv_pack": 5}).agent, (84, 84, 3), 3)
    with pytest.raises(ConfigError, match="stride-1"):
        make_networks(config.replace(config.fast(), agent={"conv_pack": 2}).agent, (84, 84, 3), 3)
    with pytest.raises(ConfigError, match=">= 1"):
        make_networks(config.replace(paper, agent={"conv_pack": 0}).agent, (84, 84, 3), 3)


@pytest.mark.parametrize("preset,hw", [("authors", (84, 84)), ("paper", (32, 64))])
def test_packed_autoencoder_is_the_same_network(preset, hw):
    """conv_pack 2 and 4: the authors' (3-16 channels) and the paper's (16) stride-1
    autoencoders give the plain ones' phi and image from the same parameters."""
    base = config.preset(preset)
    nets = make_networks(base.agent, (*hw, 3), 3)
    obs = jax.random.randint(KEY, (2, *hw, 3), 0, 256).astype(jnp.uint8)
    enc = nets.encoder.init(KEY, obs)
    phi = nets.encoder.apply(enc, obs)
    dec = nets.decoder.init(KEY, phi)
    image = nets.decoder.apply(dec, phi)
    assert float(jnp.max(phi)) > 0 and float(jnp.std(image)) > 0
    for p in (2, 4):
        packed = make_networks(config.replace(base, agent={"conv_pack": p}).agent, (*hw, 3), 3)
        assert jax.tree.map(jnp.shape, packed.encoder.init(KEY, obs)) == jax.tree.map(
            jnp.shape, enc
        )
        phi_p = packed.encoder.apply(enc, obs)
        np.testing.assert_allclose(phi_p, phi, rtol=1e-5, atol=1e-5 * float(jnp.max(phi)))
        np.testing.assert_allclose(packed.decoder.apply(dec, phi), image, rtol=1e-5, atol=1e-5)
    # The packed encoder's stride-1 convs in the other forms (the acting step's A/B; Pallas in
    # its interpreter here): the same phi, from a program with no conv of lax's in it.
    packed = make_networks(config.replace(base, agent={"conv_pack": 2}).agent, (*hw, 3), 3)
    for form in ("im2col", "pallas") if preset == "authors" else ("im2col",):
        apply = jax.jit(packed.encoder.clone(form=form).apply)
        assert "convolution" not in apply.lower(enc, obs).as_text()
        phi_f = apply(enc, obs)
        np.testing.assert_allclose(phi_f, phi, rtol=1e-5, atol=1e-5 * float(jnp.max(phi)))
    if preset == "paper":  # conv_form 'pallas' on a packed (stride-1) autoencoder: the decoder too
        given = config.replace(base, agent={"conv_pack": 2, "conv_form": "pallas"}).agent
        nets_p = make_networks(given, (*hw, 3), 3)
        assert nets_p.encoder.form == nets_p.decoder.form == "pallas"
        decode = jax.jit(nets_p.decoder.apply)
        assert "convolution" not in decode.lower(dec, phi).as_text()
        np.testing.assert_allclose(decode(dec, phi), image, rtol=1e-5, atol=1e-5)


def test_the_acting_encoders_form_resolves_per_backend_and_is_the_encoder_under_vmap():
    """act_conv_form 'auto': Pallas on a GPU for a stride-1 encoder, else the learning phase's
    own form; the agent's encode_act is the encoder in that form, the same phi from the same
    parameters. Under vmap over runs (how a GPU acts), each run's own kernels: the Pallas kernels
    (their interpreter here) and im2col batch them, XLA's convs become grouped ones."""
    authors, fast = config.authors(), config.fast()
    assert authors.agent.act_conv_form == "auto"
    assert networks.act_form_setting(authors.agent, "gpu") == "pallas"
    assert networks.act_form_setting(authors.agent, "cpu") == "xla"
    # strided: the learning phase's own form, Pallas's on a GPU (conv_form), else conv_s2d's
    assert networks.act_form_setting(fast.agent, "gpu") == "pallas"
    xla = config.replace(fast, agent={"conv_form": "xla"}).agent
    assert networks.act_form_setting(xla, "gpu") == "s2d"
    assert networks.act_form_setting(fast.agent, "cpu") == "xla"
    assert networks.act_form_setting(authors.agent) == "xla"  # this test's backend
    given = config.replace(authors, agent={"act_conv_form": "im2col"}).agent
    assert {networks.act_form_setting(given, b) for b in ("gpu", "cpu")} == {"im2col"}
    own = config.replace(fast, agent={"act_conv_form": "encoder"}).agent
    assert [networks.act_form_setting(own, b) for b in ("gpu", "cpu")] == ["pallas", "xla"]
    own = config.replace(authors, agent={"act_conv_form": "encoder"}).agent
    assert networks.act_form_setting(own, "gpu") == "s2d"  # stride 1: s2d's convs are XLA's
    with pytest.raises(ConfigError, match="act_conv_form"):
        config.replace(authors, agent={"act_conv_form": "cudnn"})
    assert make_networks(authors.agent, (16, 16, 3), 3).act_encoder is None  # the encoder itself
    assert (
        make_networks(config.replace(authors, env={"obs": "state"}).agent, (5,), 3).act_encoder
        is None
    )

    from cmc_jax.agents import make_agent

    hw, runs = (16, 12), 2
    obs = jax.random.randint(KEY, (runs, 1, *hw, 3), 0, 256).astype(jnp.uint8)
    for form, pack in (("pallas", 2), ("im2col", 1)):  # PackedConv's, FormConv's
        cfg = config.replace(authors, agent={"act_conv_form": form, "conv_pack": pack})
        agent = make_agent(cfg.agent, (*hw, 3), jnp.uint8, 3)
        assert agent.networks.act_encoder.form == form and agent.networks.encoder.form == "xla"
        params = jax.vmap(agent.init)(jax.random.split(KEY, runs)).params
        params = params.replace(encoder=jax.tree.map(lambda q: q + 0.05, params.encoder))
        ref = jax.jit(jax.vmap(agent.encode))(params, obs)
        act = jax.jit(jax.vmap(agent.encode_act))
        assert "convolution" not in act.lower(params, obs).as_text()
        got = act(params, obs)
        assert float(jnp.abs(ref[0] - ref[1]).max()) > 0  # each run's own encoder
        np.testing.assert_allclose(got, ref, rtol=1e-5, atol=1e-5 * float(jnp.abs(ref).max()))


def test_fast_decoder_is_the_same_network_computed_either_way():
    """fast's decoder (84 -> 11 x 11 x 32, three stride-2 'repeat' layers with crops): the
    depth-to-space path gives the materialised one's image from the same parameters."""
    cfg = config.fast().agent
    nets = make_networks(cfg, (84, 84, 3), action_size=3)
    phi = jax.random.normal(KEY, (2, cfg.latent_dim))
    params = nets.decoder.init(KEY, phi)
    ref = nets.decoder.clone(materialize=True)
    assert jax.tree.map(jnp.shape, ref.init(KEY, phi)) == jax.tree.map(jnp.shape, params)
    out = nets.decoder.apply(params, phi)
    assert out.shape == (2, 84, 84, 3)
    np.testing.assert_allclose(out, ref.apply(params, phi), rtol=1e-5, atol=1e-5)


def test_paper_autoencoder_has_7_conv_and_2_dense_layers():
    enc, dec, _, _ = _abstract_autoencoder(config.paper().agent, (84, 84))
    layers = [name for p in (enc, dec) for name in p["params"]]
    convs = [n for n in layers if n.startswith("Conv")]
    dense = [n for n in layers if n.startswith("Dense")]
    assert (len(convs), len(dense)) == (7, 2)


def test_decoder_strides_mirror_the_encoder():
    assert decoder_strides((2, 2), 2) == (2, 2)
    assert decoder_strides((2, 1, 3), 4) == (3, 1, 2, 1)
    assert conv_output_sizes(84, (2, 2, 2)) == (84, 42, 21, 11)
    with pytest.raises(ConfigError):
        decoder_strides((2, 2, 2), 2)


def test_encoder_scales_uint8_once():
    enc = ConvEncoder((4,), (2,), 3, 8)
    img = jax.random.randint(KEY, (2, 6, 6, 3), 0, 256).astype(jnp.uint8)
    params = enc.init(KEY, img)
    from_uint8 = enc.apply(params, img)
    from_unit_float = enc.apply(params, img.astype(jnp.float32) / 255.0)
    np.testing.assert_allclose(from_uint8, from_unit_float, rtol=1e-6, atol=1e-6)
    assert float(from_uint8.min()) >= 0.0  # the latent dense layer is ReLU (Experiments section)


def test_heads_shapes_and_ranges():
    nets = make_networks(config.ci().agent, (16, 16, 3), action_size=2)
    phi = 100.0 * jax.random.normal(KEY, (5, nets.latent_dim))
    a = jnp.zeros((5, 2))
    actor = nets.actor.init(KEY, phi)
    mu = nets.actor.apply(actor, phi)
    assert mu.shape == (5, 2)
    assert float(jnp.abs(mu).max()) <= 1.0
    q = nets.critic.apply(nets.critic.init(KEY, phi, a), phi, a)
    assert q.shape == (5,)
    assert float(jnp.abs(q).max()) > 1.0  # linear output: not squashed


def test_state_mode_has_dense_encoder_and_no_decoder():
    cfg = config.ci().agent
    nets = make_networks(cfg, (7,), action_size=3)
    assert isinstance(nets.encoder, StateEncoder)
    assert nets.decoder is None
    params = nets.encoder.init(KEY, jnp.zeros((1, 7)))
    assert nets.encoder.apply(params, jnp.ones((4, 7))).shape == (4, cfg.latent_dim)
    assert param_count(params) == (7 + 1) * cfg.state_hidden + (cfg.state_hidden + 1) * 8


def test_bfloat16_convs_compute_in_bf16_and_stay_close_to_float32():
    """Same parameters, two arithmetics: phi and the reconstruction come back float32, within
    bf16 rounding of the float32 result, but not identical (the convs really ran in bf16)."""
    cfg32 = config.ci().agent
    cfg16 = config.replace(config.ci(), agent={"compute_dtype": "bfloat16"}).agent
    n32, n16 = make_networks(cfg32, (32, 32, 3), 3), make_networks(cfg16, (32, 32, 3), 3)
    obs = jax.random.randint(KEY, (4, 32, 32, 3), 0, 256).astype(jnp.uint8)
    enc = n32.encoder.init(KEY, obs)
    phi32, phi16 = n32.encoder.apply(enc, obs), n16.encoder.apply(enc, obs)
    assert phi16.dtype == jnp.float32
    assert jax.tree.leaves(n16.encoder.init(KEY, obs))[0].dtype == jnp.float32
    scale = float(jnp.max(jnp.abs(phi32)))
    assert scale > 0
    err = float(jnp.max(jnp.abs(phi16 - phi32)))
    assert 0 < err < 3e-2 * scale
    dec = n32.decoder.init(KEY, phi32)
    r32, r16 = n32.decoder.apply(dec, phi32), n16.decoder.apply(dec, phi32)
    assert r16.dtype == jnp.float32
    rerr = float(jnp.max(jnp.abs(r16 - r32)))
    assert 0 < rerr < 3e-2 * float(jnp.max(jnp.abs(r32)))
    text = jax.jit(n16.encoder.apply).lower(enc, obs).as_text()
    assert "bf16" in text


def test_updates_with_the_depth_to_space_decoder_follow_the_materialised_one():
    """Five actor-critic updates of the tiny fast pixel agent (stride-2 'repeat' layers, grasp's
    64 x 32 image) on one minibatch, once per way of computing the decoder: the same losses and
    parameters up to float rounding."""
    import contextlib

    from cmc_jax import agents
    from experiments import bench

    cfg = config.tiny(config.fast()).agent
    assert cfg.decoder_upsample == "repeat" and set(cfg.conv_strides) == {2}
    obs_shape = (32, 64, 3)
    batch = bench._synthetic_batch(obs_shape, jnp.uint8, 3, 8, KEY)
    out = {}
    for name in (bench.MATERIALIZED, "repeat"):
        materialized = bench._materialized_repeat() if name == bench.MATERIALIZED else None
        with materialized or contextlib.nullcontext():
            agent = agents.make_agent(cfg, obs_shape, jnp.uint8, 3)
        state = agent.init(KEY)

        def five(state, batch, agent=agent):
            def body(s, _):
                s, m = agent.update(s, batch, KEY)
                return s, m["rec_loss"]

            return jax.lax.scan(body, state, None, length=5)

        out[name] = jax.jit(five)(state, batch)
    (s_ref, rec_ref), (s_new, rec_new) = out[bench.MATERIALIZED], out["repeat"]
    assert rec_ref[-1] < rec_ref[0]  # it learns
    np.testing.assert_allclose(rec_new, rec_ref, rtol=1e-5)
    for a, b in zip(jax.tree.leaves(s_new.params), jax.tree.leaves(s_ref.params), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-6)


def test_updates_with_packed_convs_follow_the_plain_ones():
    """Five actor-critic updates of a tiny stride-1 pixel agent (the authors' schedule, grasp's
    64 x 32 image) on one minibatch, with plain and with packed convs (conv_pack 2): the same
    losses and parameters up to float rounding."""
    from cmc_jax import agents
    from experiments import bench

    base = config.replace(config.tiny(config.authors()), agent={"conv_strides": (1, 1)})
    obs_shape = (32, 64, 3)
    batch = bench._synthetic_batch(obs_shape, jnp.uint8, 3, 8, KEY)
    out = {}
    for p in (1, 2):
        agent = agents.make_agent(
            config.replace(base, agent={"conv_pack": p}).agent, obs_shape, jnp.uint8, 3
        )

        def five(state, agent=agent):
            def body(s, _):
                s, m = agent.update(s, batch, KEY)
                return s, (m["rec_loss"], m["critic_loss"])

            return jax.lax.scan(body, state, None, length=5)

        out[p] = jax.jit(five)(agent.init(KEY))
    (s_ref, (rec_ref, q_ref)), (s_new, (rec_new, q_new)) = out[1], out[2]
    assert rec_ref[-1] < rec_ref[0]  # it learns
    np.testing.assert_allclose(rec_new, rec_ref, rtol=1e-5)
    np.testing.assert_allclose(q_new, q_ref, rtol=1e-4, atol=1e-7)
    # Adam divides each gradient by its own scale, so an element whose gradient is near zero moves
    # by up to the learning rate's order on rounding alone: 4 of 65,536 elements of one kernel
    # differed by 3.4e-6 in a serial run (2026-12-24). 1e-5 is 1% of one step at lr 1e-3.
    for a, b in zip(jax.tree.leaves(s_new.params), jax.tree.leaves(s_ref.params), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-5)


def test_conv_settings_resolve_auto_per_backend_and_keep_explicit_values():
    authors, fast = config.authors().agent, config.fast().agent
    assert (authors.compute_dtype, authors.conv_pack) == ("auto", "auto")  # the defaults
    # A GPU: bf16, and a pack of 2 where the convs are stride-1 and 2 divides the image.
    assert networks.conv_settings(authors, (84, 84), "gpu") == ("bfloat16", 2)
    assert networks.conv_settings(authors, (32, 64), "gpu") == ("bfloat16", 2)
    assert networks.conv_settings(authors, (85, 84), "gpu") == ("bfloat16", 1)
    assert networks.conv_settings(fast, (84, 84), "gpu") == ("bfloat16", 1)  # stride 2
    # Elsewhere: fp32, unpacked (packing is 2.4x slower on the CPU).
    assert networks.conv_settings(authors, (84, 84), "cpu") == ("float32", 1)
    assert networks.conv_settings(authors, (84, 84)) == ("float32", 1)  # this test's backend
    # Values given are kept on every backend.
    given = config.replace(config.authors(), agent={"compute_dtype": "float32", "conv_pack": 4})
    for backend in ("gpu", "cpu"):
        assert networks.conv_settings(given.agent, (84, 84), backend) == ("float32", 4)
    for bad in (0, "two", 1.5, True):
        with pytest.raises(config.ConfigError, match="conv_pack must be"):
            config.replace(config.authors(), agent={"conv_pack": bad})


def test_conv_form_resolves_per_backend_and_builds_an_agent_in_pallass_form_under_vmap():
    """conv_form 'auto': Pallas's on a GPU for a strided encoder learning every step (`fast`),
    else XLA's. In Pallas's form the agent's encoder and decoder are the same functions of the
    same parameters as XLA's, and under vmap over runs (each run's own kernels) neither lowers
    to a convolution: no grouped convs (the Pallas kernels run in their interpreter here)."""
    fast, authors, paper = config.fast(), config.authors(), config.paper()
    assert fast.agent.conv_form == "auto"
    assert networks.conv_form_setting(fast.agent, "gpu") == "pallas"
    assert networks.conv_form_setting(fast.agent, "cpu") == "xla"
    assert networks.conv_form_setting(fast.agent) == "xla"  # this test's backend
    # One run alone has nothing for vmap to batch: XLA's form (1.06x faster on an H200).
    assert networks.conv_form_setting(fast.agent, "gpu", runs=1) == "xla"
    assert networks.conv_form_setting(fast.agent, "gpu", runs=2) == "pallas"
    pallas = config.replace(fast, agent={"conv_form": "pallas"}).agent  # named: kept
    assert networks.conv_form_setting(pallas, "gpu", runs=1) == "pallas"
    once = config.replace(fast, agent={"learn_every": "episode"}).agent  # split: plain convs
    assert networks.conv_form_setting(once, "gpu") == "xla"
    for stride1 in (authors.agent, paper.agent):  # untimed in Pallas's form: XLA's
        assert networks.conv_form_setting(stride1, "gpu") == "xla"
    given = config.replace(authors, agent={"conv_form": "pallas"}).agent
    assert {networks.conv_form_setting(given, b) for b in ("gpu", "cpu")} == {"pallas"}
    with pytest.raises(ConfigError, match="conv_form"):
        config.replace(fast, agent={"conv_form": "im2col"})

    from cmc_jax.agents import make_agent

    hw, runs = (16, 12), 2
    small = {"conv_features": (4, 6), "conv_strides": (2, 2), "decoder_features": (5,)}
    base = config.replace(fast, agent={**small, "latent_dim": 7, "conv_form": "xla"})
    obs = jax.random.randint(KEY, (runs, 3, *hw, 3), 0, 256).astype(jnp.uint8)
    agents = {
        form: make_agent(
            config.replace(base, agent={"conv_form": form}).agent, (*hw, 3), jnp.uint8, 3
        )
        for form in ("xla", "pallas")
    }
    nets = agents["pallas"].networks
    assert nets.encoder.form == "pallas" and nets.act_encoder is None  # it acts in its own form
    assert nets.decoder.form == "pallas" and nets.decoder.pack_output
    assert agents["xla"].networks.encoder.form == "xla"
    params = jax.vmap(agents["xla"].init)(jax.random.split(KEY, runs)).params
    params = jax.tree.map(lambda q: q + 0.05, params)  # nonzero biases

    def autoencode(agent):
        def one(p, o):
            return agent.encode(p, o), agent.decode(p, agent.encode(p, o))

        return jax.jit(jax.vmap(one))

    ref = autoencode(agents["xla"])(params, obs)
    fn = autoencode(agents["pallas"])
    assert "convolution" not in fn.lower(params, obs).as_text()
    assert "convolution" in autoencode(agents["xla"]).lower(params, obs).as_text()
    for a, b in zip(fn(params, obs), ref, strict=True):
        assert float(jnp.abs(b[0] - b[1]).max()) > 0  # each run's own network
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-5 * float(jnp.abs(b).max()))


def test_conv_s2d_resolves_per_backend_and_builds_the_space_to_depth_forms():
    fast = config.fast().agent
    assert fast.conv_s2d == "auto"
    assert networks.s2d_setting(fast, "gpu") and not networks.s2d_setting(fast, "cpu")
    assert not networks.s2d_setting(fast)  # this test's backend
    on = config.replace(config.fast(), agent={"conv_s2d": True}).agent
    assert networks.s2d_setting(on, "cpu")
    nets = make_networks(on, (84, 84, 3), 3)
    assert nets.encoder.form == "s2d" and nets.decoder.pack_output
    nets = make_networks(fast, (84, 84, 3), 3)
    assert nets.encoder.form == "xla" and not nets.decoder.pack_output
    for bad in ("yes", 1, None):
        with pytest.raises(config.ConfigError, match="conv_s2d must be"):
            config.replace(config.fast(), agent={"conv_s2d": bad})
