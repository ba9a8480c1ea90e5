"""cmc_jax.pallas_conv: the Pallas kernels (in Pallas's interpreter on the CPU) against numpy
sums and lax's conv."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cmc_jax import pallas_conv


def test_the_shifted_kernels_are_their_sums_over_every_block_and_step(monkeypatch):
    """shifted_matmul's rows and shifted_gram's per-tap sums against numpy, with blocks of 8
    rows, 2 programs of 4 steps each and 3 of 3 (one step masked): an off-by-one in a block's
    start, a step or a tap's shift changes some row or sum, and so would a masked step that
    added its block again; gram_rows rounds to whole blocks (whole programs' steps before)."""
    kh, kw, wp, n, c, f = 2, 3, 5, 64, 16, 16
    shifts = [u * wp + v for u in range(kh) for v in range(kw)]
    rng = np.random.default_rng(0)
    src = rng.normal(size=(n + max(shifts), c)).astype(np.float32)
    taps = rng.normal(size=(kh * kw, c, f)).astype(np.float32)
    dy = rng.normal(size=(n, f)).astype(np.float32)
    got = pallas_conv.shifted_matmul(jnp.asarray(src), jnp.asarray(taps), tuple(shifts), n, 8)
    want = sum(src[s : s + n] @ taps[t] for t, s in enumerate(shifts))
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-4)
    want = np.stack([src[s : s + n].T @ dy for s in shifts])
    # 8 blocks: 2 programs of 4 steps, and 3 of 3 whose last step past the blocks adds nothing
    for programs in (2, 3):
        gram = pallas_conv.shifted_gram(
            jnp.asarray(src), jnp.asarray(dy), (kh, kw, wp), 8, programs
        )
        np.testing.assert_allclose(gram, want, rtol=1e-5, atol=1e-4)
    # dy read at an offset (ONE_GRAD_COPY's front-padded copy): rows before it must not count
    front = rng.normal(size=(7, f)).astype(np.float32)
    gram = pallas_conv.shifted_gram(
        jnp.asarray(src), jnp.asarray(np.concatenate([front, dy])), (kh, kw, wp), 8, 3, offset=7
    )
    np.testing.assert_allclose(gram, want, rtol=1e-5, atol=1e-4)
    # with dy's column sums (FUSED_BIAS's bias gradient): the masked step and the front rows
    # must not count in them either, and the gram stays the same
    gram, sums = pallas_conv.shifted_gram(
        jnp.asarray(src),
        jnp.asarray(np.concatenate([front, dy])),
        (kh, kw, wp),
        8,
        3,
        offset=7,
        sums=True,
    )
    np.testing.assert_allclose(gram, want, rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose(sums, dy.sum(0), rtol=1e-5, atol=1e-4)
    assert pallas_conv.gram_rows(1000, 8, 4) == 1000 and pallas_conv.gram_rows(5, 8, 4) == 8
    monkeypatch.setattr(pallas_conv, "PAD_TO_PROGRAMS", True)  # the rows before: whole steps
    assert pallas_conv.gram_rows(1000, 8, 4) == 1024 and pallas_conv.gram_rows(5, 8, 4) == 8
    with pytest.raises(ValueError, match="shifted_matmul"):
        pallas_conv.shifted_matmul(jnp.asarray(src), jnp.asarray(taps), tuple(shifts), 60, 8)


@pytest.mark.parametrize(
    "shape,kernel,pads",
    [
        ((2, 7, 6, 3), (3, 3, 3, 5), ((1, 1), (1, 1))),  # SAME, 3 -> 5 channels (padded to 16)
        ((1, 5, 9, 12), (2, 2, 12, 32), ((0, 0), (0, 0))),  # conv_s2d's first conv: VALID
        ((3, 4, 4, 20), (3, 2, 20, 3), ((1, 2), (0, 1))),  # uneven pads, a 3 x 2 kernel
    ],
)
@pytest.mark.parametrize(
    "one_grad_copy,bias", [(False, None), (True, None), (True, "fused"), (False, "xla")]
)
def test_pallas_conv_is_laxs_conv_with_its_gradients(
    shape, kernel, pads, one_grad_copy, bias, monkeypatch
):
    """pallas_conv.conv against lax.conv_general_dilated: the values and the gradients of the
    input and the kernel under a random cotangent (its custom VJP: the reversed shifts for the
    input, shifted_gram for the kernel, on its own copy of the gradient or on the input's), and
    with a bias its gradient (FUSED_BIAS: shifted_gram's column sums; else XLA's)."""
    monkeypatch.setattr(pallas_conv, "ONE_GRAD_COPY", one_grad_copy)
    monkeypatch.setattr(pallas_conv, "FUSED_BIAS", bias == "fused")
    kx, kk, kc, kb = jax.random.split(jax.random.PRNGKey(0), 4)
    x = jax.random.normal(kx, shape)
    w = jax.random.normal(kk, kernel)
    b = jax.random.normal(kb, kernel[-1:]) if bias else None

    def lax_conv(x, w, b):
        dn = ("NHWC", "HWIO", "NHWC")
        y = jax.lax.conv_general_dilated(x, w, (1, 1), pads, dimension_numbers=dn)
        return y if b is None else y + b

    ref = lax_conv(x, w, b)
    ct = jax.random.normal(kc, ref.shape)
    got = pallas_conv.conv(x, w, pads, b)
    assert got.shape == ref.shape
    np.testing.assert_allclose(got, ref, rtol=1e-5, atol=1e-4)

    def grads(f):
        argnums = (0, 1, 2) if bias else (0, 1)
        return jax.grad(lambda x, w, b: jnp.sum(f(x, w, b) * ct), argnums=argnums)(x, w, b)

    pallas = grads(lambda x, w, b: pallas_conv.conv(x, w, pads, b))
    for a, b in zip(pallas, grads(lax_conv), strict=True):
        assert a.shape == b.shape
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-4 * float(jnp.abs(b).max()))


@pytest.mark.parametrize(
    "shape,k,f1,f2,pads",
    [
        ((2, 7, 6, 3), 3, 5, 4, ((1, 1), (1, 1))),  # SAME 3x3, channels padded to 16
        ((1, 5, 9, 20), 3, 24, 3, ((1, 1), (1, 1))),  # 20 -> 24 -> 3 (32, 32, 16 inside)
        ((2, 4, 5, 3), 2, 6, 2, ((0, 1), (1, 0))),  # a 2x2 kernel, uneven pads
    ],
)
def test_conv_pair_is_two_lax_convs_with_a_relu_between(shape, k, f1, f2, pads):
    """pallas_conv.conv_pair against conv(relu(conv(x) + b1)) + b2 in lax: the values and all
    five gradients under a random cotangent. The map between the convs lives in the kernels'
    layout (its cut-off rows zeroed, zero margins written by the kernels), so a mask or margin
    gone wrong reads garbage into the second conv or the first conv's gradients."""
    ks = jax.random.split(jax.random.PRNGKey(1), 6)
    x = jax.random.normal(ks[0], shape)
    k1 = 0.5 * jax.random.normal(ks[1], (k, k, shape[-1], f1))
    b1 = jax.random.normal(ks[2], (f1,))  # about half the ReLU's inputs below 0
    k2 = 0.5 * jax.random.normal(ks[3], (k, k, f1, f2))
    b2 = jax.random.normal(ks[4], (f2,))

    def lax_pair(x, k1, b1, k2, b2, pads):
        dn = ("NHWC", "HWIO", "NHWC")
        conv = lambda x, w: jax.lax.conv_general_dilated(x, w, (1, 1), pads, dimension_numbers=dn)  # noqa: E731
        return conv(jax.nn.relu(conv(x, k1) + b1), k2) + b2

    ref = lax_pair(x, k1, b1, k2, b2, pads)
    got = pallas_conv.conv_pair(x, k1, b1, k2, b2, pads)
    assert got.shape == ref.shape
    np.testing.assert_allclose(got, ref, rtol=1e-5, atol=1e-4 * float(jnp.abs(ref).max()))
    ct = jax.random.normal(ks[5], ref.shape)

    def grads(f):
        loss = lambda *a: jnp.sum(f(*a, pads) * ct)  # noqa: E731
        return jax.grad(loss, argnums=(0, 1, 2, 3, 4))(x, k1, b1, k2, b2)

    for a, b in zip(grads(pallas_conv.conv_pair), grads(lax_pair), strict=True):
        assert a.shape == b.shape
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-4 * float(jnp.abs(b).max()))


def test_conv_pair_refuses_what_it_cannot_pair():
    """Two convs of one padded grid only: a first conv that shrinks the map, or pads the
    second cannot share, are refused (pair_fits says so first)."""
    x, k1, k2 = (2, 7, 6, 3), (3, 3, 3, 5), (3, 3, 5, 4)
    assert pallas_conv.pair_fits(((1, 1), (1, 1)), x, k1, k2)
    assert not pallas_conv.pair_fits(((0, 0), (0, 0)), x, k1, k2)  # VALID: the map shrinks
    assert not pallas_conv.pair_fits(((1, 1), (1, 1)), x, k1, (3, 3, 4, 4))  # channels
    with pytest.raises(ValueError, match="conv_pair"):
        z = jnp.zeros
        pallas_conv.conv_pair(z(x), z(k1), z(5), z(k2), z(4), ((0, 0), (0, 0)))
