"""A stride-1 NHWC conv as Pallas kernels: the small-channel convs of issue 21's point 3.

The conv of a map padded to [B, Hp, Wp, C] with a k_h x k_w kernel is, on the map flattened to
rows r = (b, i, j), a sum over taps of shifted matmuls: y[r] = sum_t x[r + s_t] @ w_t with
s_t = u Wp + v for tap t = (u, v). Computed at every row of the padded grid, the rows with
i < Ho and j < Wo are the conv's output; the others (a wrapped read into the next row or image)
are cut off, which costs Hp Wp / (Ho Wo) of the FLOPs (1.10 at 42x42 with a 3x3 SAME conv).
So one kernel, `shifted_matmul`, is the forward pass, and the same kernel with the shifts
reversed and each tap transposed is the input's gradient; `shifted_gram` sums x[r + s_t]^T dy[r]
over rows for the kernel's. Each reads the input once from memory (the taps re-read it from
cache), never builds im2col's k^2 copies, and accumulates in fp32.

Channel counts are padded with zeros to a power of two of at least 16 (what a tensor-core dot
takes), inside: the function and its gradients are those of the unpadded conv. On a CPU the
kernels run in Pallas's interpreter, which is how the tests check them; on a GPU they lower to
Triton. networks' conv form 'pallas' (CONV_FORMS) runs a network's convs this way, each with its
bias (whose gradient FUSED_BIAS can take from `shifted_gram`'s pass over the output's gradient)."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from jax.experimental import pallas as pl
from jax.experimental.pallas import triton as pltriton

BLOCK = 128
"""Rows of the flattened map per program: a [BLOCK, F] fp32 accumulator per program. This and
the settings below are read when a conv is traced, so a benchmark can sweep them (bench
convlayers' 'pallas' rows and bench_train's `pallas_tiling` name the values they ran with)."""
GRAM_PROGRAMS = 32
"""Programs of the kernel's gradient (at most): each sums its share of the rows' blocks, then
XLA sums the programs' partial [taps, C, F] (GRAM_PROGRAMS x taps x C x F fp32: 4.7 MB for 9 x
32 x 128, times the runs under vmap). 5 fast reach pixel seeds on an H100 (2026-12-24,
BENCHMARKS.md; s for 50 steps): 8 programs 1.433, 16 1.438, 32 1.411-1.424, 64 1.446, 128
1.504-1.521 (the value before); the taps' grid axis and vmap's keep the card's SMs busy."""
PAD_TO_PROGRAMS = False
"""False (the default): the kernels run over the padded grid's rows rounded up to whole blocks,
the gradient's last program masking its steps past them. True: rounded up to whole steps of
GRAM_PROGRAMS programs, the form before 2026-12-24 night (1.21-1.78x the rows at fast's 12x12
to 23x23 maps, 1.12x its convs' FLOPs), kept for the A/B on a card (gpu_session.sh tiling:
1.612 against 1.504 s, the same 5 seeds at 128 programs)."""


NUM_WARPS = 4
"""Triton's warps per program."""
NUM_STAGES = 2
"""Triton's software-pipelining stages: how many of a loop's loads it issues ahead of their use
(shifted_gram's loop over its blocks of rows; shifted_matmul's taps are unrolled, not a loop).
2 (the default, what the kernels always ran with) is the fastest on an H100: 5 fast reach pixel
seeds (s for 50 steps, one process, gpu_session.sh stages, 2026-12-25) 1.295 and 1.314 at 2,
1.313 at 3, 1.345 at 4, 1.391 at 1 (BENCHMARKS.md)."""
ONE_GRAD_COPY = True
"""True (the default since 2026-12-24 late): the backward pass puts the output's gradient on the
padded grid once, in the copy the input's gradient reads (front-padded by the largest shift), and
the kernel's gradient reads that copy at its offset. False: a second copy without the front pad
for the kernel's gradient (the form before). The same sums (bit-identical rows on the CPU). On an
H100, 5 fast reach pixel seeds (s for 50 steps, each pair one process): 1.418 -> 1.337 and
1.447 -> 1.343 (gpu_session.sh tiling), 20 fast reach pixel runs 1.104 -> 1.027 s an episode
(BENCHMARKS.md)."""


FUSED_BIAS = True
"""True (the default since 2026-12-25): conv(..., bias=b)'s bias gradient comes out of the kernel
gradient's pass over the output's gradient (shifted_gram's column sums, in the first tap's
programs), not from XLA's reduce of that gradient, which reads its inputs (the ReLU's and the
upstream gradient) a second time: on an H100 (2026-12-24 late, floors.dearest_kernels) 635 MB an
update of 5 fast runs for the decoder's 42x42 conv, whose reduce took 0.82 ms of a 27.4 ms step.
False: conv + b, its gradient XLA's (the form before). The same sums up to their order. On an
H100, 5 fast reach pixel seeds (s for 50 steps, one process, gpu_session.sh tiling): 1.339 and
1.342 off against 1.311 and 1.320 on (1.02x), 384.5 -> 340.2 GB an episode by XLA's count
(BENCHMARKS.md)."""


PAIR = True
"""True (the default since 2026-12-25): networks' decoder in Pallas's form runs its last two convs
(the packed 42x42 upsampling conv, its ReLU and the packed output conv at `fast`'s defaults) as
one conv_pair, so that the map between them and its gradient stay in the kernels' layout: the
output conv's input pad (the ReLU fused in) and the 42x42 conv's masked gradient pad were 635 +
952 MB an update of 5 fast runs on an H100, 0.85 + 1.14 ms of a 25.5 ms kernel step. The same
bits in fp32 (tests/test_networks.py); in bf16 one rounding where the convs apart round twice
(their biases added to the fp32 sums before the cast). Where the pair does not fit (pair_fits)
the two convs run apart. False: always apart (the form before). On an H100, 5 fast reach pixel
seeds (s for 50 steps, one process, gpu_session.sh tiling): 1.300 and 1.311 off against 1.244
and 1.256 on (1.04-1.05x), 340.2 -> 289.5 GB an episode by XLA's count; 20 fast reach pixel
runs 1.025 -> 0.979 s an episode (BENCHMARKS.md)."""


SETTINGS = (
    "BLOCK",
    "NUM_WARPS",
    "NUM_STAGES",
    "GRAM_PROGRAMS",
    "PAD_TO_PROGRAMS",
    "ONE_GRAD_COPY",
    "FUSED_BIAS",
    "PAIR",
)
"""The module settings above: read when the kernels are traced, so they shape a program."""


def settings() -> dict:
    """The settings' values now, by lower-case name (what a program traced now runs with)."""
    return {name.lower(): globals()[name] for name in SETTINGS}


def _channels(c: int) -> int:
    return max(16, 1 << (c - 1).bit_length())


def _interpret() -> bool:
    return jax.default_backend() != "gpu"


def _params():
    """Triton's compiler parameters: they pick the Triton backend on a GPU (Mosaic GPU, the other,
    would copy each input's block into shared memory, and these read rows at offsets)."""
    return pltriton.CompilerParams(num_warps=NUM_WARPS, num_stages=NUM_STAGES)


def shifted_matmul(
    src,
    taps,
    shifts,
    n: int,
    block: int | None = None,
    *,
    bias=None,
    relu: bool = False,
    valid: tuple[int, int, int, int, int] | None = None,
    gate=None,
    margins: tuple[int, int] = (0, 0),
):
    """out[r] = sum_t src[r + shifts[t]] @ taps[t] for r < n, in fp32, cast to src's dtype.

    src [n + max(shifts), C] (n a multiple of `block`, default BLOCK), taps [T, C, F], shifts
    T static ints. The rest is conv_pair's, applied to the fp32 sum before the cast, in order:
    `bias` [F] (fp32) added; `relu`; `valid` = (hp, wp, ho, wo, n_grid): the rows of a padded
    grid outside the conv's output set to 0; `gate` = (g, offset): rows where g[offset + r] <= 0
    set to 0 (a ReLU's gradient, g its output). `margins` = (front, back), each at most block:
    the output is [front + n + block, F] with row r at front + r, zeros in the front rows and
    the `back` rows after the last, and the rest of the last block's rows not written."""
    block = block or BLOCK
    t_, c, f = taps.shape
    front, back = margins
    if n % block or src.shape[0] < n + max(shifts) or len(shifts) != t_:
        raise ValueError(f"shifted_matmul: src {src.shape}, n {n}, block {block}, {t_} taps")
    if not (0 <= front <= block and 0 <= back <= block):
        raise ValueError(f"shifted_matmul: margins {margins} must be within 0..{block}")
    g_off = gate[1] if gate is not None else 0
    if gate is not None and (gate[0].shape[0] < g_off + n or gate[0].shape[1] != f):
        raise ValueError(f"shifted_matmul: gate {gate[0].shape} at {g_off} for {n} x {f}")
    extras = [a for a in (bias, gate[0] if gate is not None else None) if a is not None]
    padded = margins != (0, 0)

    def kernel(src_ref, w_ref, *refs):
        *extra_refs, out_ref = refs
        i = pl.program_id(0)
        acc = jnp.zeros((block, f), jnp.float32)
        for t, s in enumerate(shifts):
            xs = src_ref[pl.ds(i * block + s, block), :]
            acc += jnp.dot(xs, w_ref[t], preferred_element_type=jnp.float32)
        extra = iter(extra_refs)
        if bias is not None:
            acc += next(extra)[...].astype(jnp.float32)[None, :]
        if relu:
            acc = jnp.maximum(acc, 0.0)
        if valid is not None:
            hp, wp, ho, wo, n_grid = valid
            r = i * block + jax.lax.broadcasted_iota(jnp.int32, (block, f), 0)
            keep = (r % wp < wo) & ((r // wp) % hp < ho) & (r < n_grid)
            acc = jnp.where(keep, acc, 0.0)
        if gate is not None:
            acc = jnp.where(next(extra)[pl.ds(g_off + i * block, block), :] > 0, acc, 0.0)
        if not padded:
            out_ref[...] = acc.astype(out_ref.dtype)
            return
        out_ref[pl.ds(front + i * block, block), :] = acc.astype(out_ref.dtype)
        rows = jax.lax.broadcasted_iota(jnp.int32, (block, f), 0)
        zeros = jnp.zeros((block, f), out_ref.dtype)

        @pl.when(i == 0)
        def _():
            pltriton.store(out_ref.at[pl.ds(0, block), :], zeros, mask=rows < front)

        @pl.when(i == n // block - 1)
        def _():
            pltriton.store(out_ref.at[pl.ds(front + n, block), :], zeros, mask=rows < back)

    rows_out = front + n + block if padded else n
    specs = [pl.BlockSpec(a.shape, lambda i, d=a.ndim: (0,) * d) for a in extras]
    return pl.pallas_call(
        kernel,
        out_shape=jax.ShapeDtypeStruct((rows_out, f), src.dtype),
        grid=(n // block,),
        in_specs=[
            pl.BlockSpec(src.shape, lambda i: (0, 0)),
            pl.BlockSpec((t_, c, f), lambda i: (0, 0, 0)),
            *specs,
        ],
        out_specs=(
            pl.BlockSpec((rows_out, f), lambda i: (0, 0))
            if padded
            else pl.BlockSpec((block, f), lambda i: (i, 0))
        ),
        interpret=_interpret(),
        compiler_params=_params(),
    )(src, taps, *extras)


def shifted_gram(
    src,
    dy,
    window: tuple[int, int, int],
    block=None,
    programs=None,
    offset: int = 0,
    sums: bool = False,
    rows: int | None = None,
):
    """sum_r src[r + s_t]^T dy[offset + r] for each tap t = (u, v) of a kh x kw kernel,
    s_t = u wp + v (window = (kh, kw, wp)): [kh kw, C, F] in fp32. dy [offset + n, F], n a
    multiple of block; src [n + max(s_t), C]. The grid is (programs, taps), taps fastest, so the
    programs of one share of rows run together and read its dy through the cache. Each program
    sums `steps` blocks; where the programs' steps overrun the blocks, the last program's extra
    steps re-read the last block and add nothing. block, programs: BLOCK, GRAM_PROGRAMS by
    default. sums: also sum_r dy[offset + r] ([F] in fp32, a bias's gradient), which the first
    tap's programs add up from the blocks the other taps' programs read beside them. rows: n,
    where dy has rows after them (default: all of dy's after the offset)."""
    block, programs = block or BLOCK, programs or GRAM_PROGRAMS
    n, f = (dy.shape[0] - offset if rows is None else rows), dy.shape[1]
    c = src.shape[1]
    kh, kw, wp = window
    nb = n // block
    bad = n % block or nb < 1 or offset < 0 or dy.shape[0] < offset + n
    if bad or src.shape[0] < n + (kh - 1) * wp + kw - 1:
        raise ValueError(f"shifted_gram: src {src.shape}, dy {dy.shape}, block {block}")
    steps = -(-nb // programs)
    p = -(-nb // steps)  # at most `programs`, and fewer than `steps` masked steps in all
    masked = p * steps > nb

    def kernel(src_ref, dy_ref, out_ref, *sum_ref):
        i, t = pl.program_id(0), pl.program_id(1)
        s = (t // kw) * wp + t % kw

        def step_rows(k):  # the k-th step's first row, and whether its block is one of the n
            b = i * steps + k
            return (jnp.minimum(b, nb - 1) if masked else b) * block, b < nb

        def body(k, acc):
            r, live = step_rows(k)
            xs = src_ref[pl.ds(r + s, block), :]
            g = dy_ref[pl.ds(r + offset, block), :]
            d = jnp.dot(xs.T, g, preferred_element_type=jnp.float32)
            return acc + (jnp.where(live, d, 0.0) if masked else d)

        out_ref[0, 0] = jax.lax.fori_loop(0, steps, body, jnp.zeros((c, f), jnp.float32))
        if sums:  # the other taps' programs leave this block alone: it is tap 0's

            def column_sums(k, acc):
                r, live = step_rows(k)
                g = jnp.sum(dy_ref[pl.ds(r + offset, block), :].astype(jnp.float32), 0)
                return acc + (jnp.where(live, g, 0.0) if masked else g)[None]

            @pl.when(t == 0)
            def _():
                sum_ref[0][0] = jax.lax.fori_loop(
                    0, steps, column_sums, jnp.zeros((1, f), jnp.float32)
                )

    out_shape = [jax.ShapeDtypeStruct((p, kh * kw, c, f), jnp.float32)]
    out_specs = [pl.BlockSpec((1, 1, c, f), lambda i, t: (i, t, 0, 0))]
    if sums:
        out_shape.append(jax.ShapeDtypeStruct((p, 1, f), jnp.float32))
        out_specs.append(pl.BlockSpec((1, 1, f), lambda i, t: (i, 0, 0)))
    out = pl.pallas_call(
        kernel,
        out_shape=out_shape,
        grid=(p, kh * kw),
        in_specs=[
            pl.BlockSpec(src.shape, lambda i, t: (0, 0)),
            pl.BlockSpec(dy.shape, lambda i, t: (0, 0)),
        ],
        out_specs=out_specs,
        interpret=_interpret(),
        compiler_params=_params(),
    )(src, dy)
    if sums:
        return out[0].sum(0), out[1].sum((0, 1))
    return out[0].sum(0)


def gram_rows(n_grid: int, block: int | None = None, programs: int | None = None) -> int:
    """The rows the kernels run over: n_grid rounded up to whole blocks (BLOCK); with
    PAD_TO_PROGRAMS, also to whole steps of `programs` (GRAM_PROGRAMS) where there are more
    blocks than programs."""
    block, programs = block or BLOCK, programs or GRAM_PROGRAMS
    nb = -(-n_grid // block)
    if PAD_TO_PROGRAMS and nb > programs:
        nb = -(-nb // programs) * programs
    return nb * block


def conv(x: jax.Array, kernel: jax.Array, pads, bias: jax.Array | None = None) -> jax.Array:
    """lax.conv_general_dilated(x, kernel, (1, 1), pads) in NHWC / HWIO, x and kernel of one
    dtype, computed by the Pallas kernels above, plus `bias` [F] (cast to x's dtype) if given,
    whose gradient comes from the kernels' pass where FUSED_BIAS says so. pads: ((lo, hi), (lo,
    hi)) of rows, columns."""
    pads = tuple((int(lo), int(hi)) for lo, hi in pads)
    shapes = (tuple(x.shape), tuple(kernel.shape))
    if bias is None:
        return _conv(x, kernel, pads, *shapes)
    if FUSED_BIAS:
        return _conv_bias(x, kernel, bias.astype(x.dtype), pads, *shapes)
    return _conv(x, kernel, pads, *shapes) + bias.astype(x.dtype)


# The shapes are static arguments rather than residuals: a residual must be an array in some
# jax versions, and the backward pass needs them as Python ints.
@functools.partial(jax.custom_vjp, nondiff_argnums=(2, 3, 4))
def _conv(x, kernel, pads, x_shape, k_shape):
    del x_shape, k_shape
    return _forward(x, kernel, pads)[0]


def _geometry(x_shape, k_shape, pads):
    b, h, w, c = x_shape
    kh, kw, _, f = k_shape
    (lh, hh), (lw, hw) = pads
    hp, wp = h + lh + hh, w + lw + hw
    ho, wo = hp - kh + 1, wp - kw + 1
    if ho < 1 or wo < 1:
        raise ValueError(f"conv: a {kh}x{kw} kernel on a {hp}x{wp} padded map")
    n_grid = b * hp * wp
    shifts = tuple(u * wp + v for u in range(kh) for v in range(kw))
    return hp, wp, ho, wo, n_grid, gram_rows(n_grid), shifts, _channels(c), _channels(f)


def _operands(x, kernel, pads):
    """The kernels' operands of conv(x, kernel, pads): x on its padded grid as rows (with the
    rows the shifts read past it), and the kernel as [taps, C, F], channels padded."""
    c = x.shape[-1]
    hp, wp, ho, wo, n_grid, n, shifts, cp, fp = _geometry(x.shape, kernel.shape, pads)
    (lh, hh), (lw, hw) = pads
    xp = jnp.pad(x, ((0, 0), (lh, hh), (lw, hw), (0, cp - c)))
    src = jnp.pad(xp.reshape(n_grid, cp), ((0, n - n_grid + max(shifts)), (0, 0)))
    return src, _taps(kernel, cp, fp)


def _taps(kernel, cp: int, fp: int):
    """kernel [kh, kw, C, F] as [kh kw, cp, fp], its channels padded with zeros."""
    c, f = kernel.shape[2:]
    return jnp.pad(kernel, ((0, 0), (0, 0), (0, cp - c), (0, fp - f))).reshape(-1, cp, fp)


def _on_grid(dy, hp: int, wp: int, fp: int):
    """dy [B, Ho, Wo, F] as rows of the padded grid (B hp wp, fp), zero where a conv's rows were
    cut off."""
    b, ho, wo, f = dy.shape
    return jnp.pad(dy, ((0, 0), (0, hp - ho), (0, wp - wo), (0, fp - f))).reshape(-1, fp)


def _forward(x, kernel, pads):
    hp, wp, ho, wo, n_grid, n, shifts, cp, fp = _geometry(x.shape, kernel.shape, pads)
    src, taps = _operands(x, kernel, pads)
    y = shifted_matmul(src, taps, shifts, n)[:n_grid].reshape(x.shape[0], hp, wp, fp)
    return y[:, :ho, :wo, : kernel.shape[-1]], (src, taps)


def _fwd(x, kernel, pads, x_shape, k_shape):
    del x_shape, k_shape
    return _forward(x, kernel, pads)


def _bwd(pads, x_shape, k_shape, res, dy):
    return _grads(pads, x_shape, k_shape, res, dy, sums=False)


def _grads(pads, x_shape, k_shape, res, dy, sums: bool):
    """The conv's input and kernel gradients under the cotangent dy, and with `sums` dy's sum
    over its rows too (the bias's gradient, from the kernel gradient's pass)."""
    src, taps = res
    b, h, w, c = x_shape
    kh, kw, _, f = k_shape
    hp, wp, ho, wo, n_grid, n, shifts, cp, fp = _geometry(x_shape, k_shape, pads)
    (lh, _), (lw, _) = pads
    g = _on_grid(dy, hp, wp, fp)  # zero where the forward pass's rows were cut off
    # dx_padded[q] = sum_t g[q - s_t] @ taps[t]^T: g shifted by max(s) - s_t from a front pad
    top = max(shifts)
    back = tuple(top - s for s in shifts)
    dsrc = jnp.pad(g, ((top, n - n_grid), (0, 0)))
    dxp = shifted_matmul(dsrc, taps.transpose(0, 2, 1), back, n)[:n_grid]
    dx = dxp.reshape(b, hp, wp, cp)[:, lh : lh + h, lw : lw + w, :c]
    if ONE_GRAD_COPY:  # the kernel's gradient reads dsrc past its front pad
        dw = shifted_gram(src, dsrc, (kh, kw, wp), offset=top, sums=sums)
    else:
        dw = shifted_gram(src, jnp.pad(g, ((0, n - n_grid), (0, 0))), (kh, kw, wp), sums=sums)
    dw, db = dw if sums else (dw, None)
    dw = dw.reshape(kh, kw, cp, fp)[:, :, :c, :f]
    grads = (dx.astype(src.dtype), dw.astype(taps.dtype))
    return (*grads, db[:f].astype(dy.dtype)) if sums else grads


_conv.defvjp(_fwd, _bwd)


@functools.partial(jax.custom_vjp, nondiff_argnums=(3, 4, 5))
def _conv_bias(x, kernel, bias, pads, x_shape, k_shape):
    del x_shape, k_shape
    return _forward(x, kernel, pads)[0] + bias


def _bias_fwd(x, kernel, bias, pads, x_shape, k_shape):
    del x_shape, k_shape
    y, res = _forward(x, kernel, pads)
    return y + bias, res


def _bias_bwd(pads, x_shape, k_shape, res, dy):
    return _grads(pads, x_shape, k_shape, res, dy, sums=True)


_conv_bias.defvjp(_bias_fwd, _bias_bwd)


def conv_pair(x, k1, b1, k2, b2, pads):
    """conv(relu(conv(x, k1, pads) + b1), k2, pads) + b2, two stride-1 convs of one size (each
    keeps the map's height and width, `pads` the same), with the map between them never
    leaving the kernels' layout: the first conv's kernel adds b1, applies the ReLU and zeroes
    the padded grid's cut-off rows, writing its output where the second conv reads it (the
    grid's rows shifted by the pad, zero margins around); in the backward pass the second
    conv's input gradient is masked by the ReLU in its kernel and written where the first
    conv's gradients read it. So neither the ReLU, nor the pad between the convs, nor the
    masked gradient's pad is a pass of XLA's of its own. The biases' gradients come from the
    kernel gradients' passes (FUSED_BIAS's sums). The same function as the two convs apart, up
    to rounding: the biases are added to the fp32 sums before the cast to x's dtype."""
    pads = tuple((int(lo), int(hi)) for lo, hi in pads)
    shapes = (tuple(x.shape), tuple(k1.shape), tuple(k2.shape))  # _pair_fwd checks them
    dt = x.dtype
    return _pair(x, k1, b1.astype(dt), k2, b2.astype(dt), pads, *shapes)


def pair_fits(pads, x_shape, k1_shape, k2_shape) -> bool:
    """Whether conv_pair takes these shapes (else it raises ValueError)."""
    try:
        _pair_geometry(tuple((int(lo), int(hi)) for lo, hi in pads), x_shape, k1_shape, k2_shape)
    except ValueError:
        return False
    return True


def _pair_geometry(pads, x_shape, k1_shape, k2_shape):
    g1 = _geometry(x_shape, k1_shape, pads)
    hp, wp, ho, wo, n_grid, n, shifts1, cp, f1p = g1
    b, h, w, c = x_shape
    mid = (b, ho, wo, k1_shape[3])
    g2 = _geometry(mid, k2_shape, pads)
    (lh, _), (lw, _) = pads
    front = lh * wp + lw  # the first conv's row r is the second's padded position front + r
    back = max(g2[6]) - front
    ok = (ho, wo) == (h, w) and k2_shape[2] == k1_shape[3] and g2[:2] == (hp, wp)
    if not ok or max(front, back, max(shifts1)) > BLOCK or back < 0:
        raise ValueError(
            f"conv_pair: kernels {k1_shape}, {k2_shape} with pads {pads} on {x_shape}: two"
            f" same-size convs of one padded grid, its largest shift at most {BLOCK} rows"
        )
    return g1, g2, front, back


@functools.partial(jax.custom_vjp, nondiff_argnums=(5, 6, 7, 8))
def _pair(x, k1, b1, k2, b2, pads, x_shape, k1_shape, k2_shape):
    return _pair_fwd(x, k1, b1, k2, b2, pads, x_shape, k1_shape, k2_shape)[0]


def _pair_fwd(x, k1, b1, k2, b2, pads, x_shape, k1_shape, k2_shape):
    g1, g2, front, back = _pair_geometry(pads, x_shape, k1_shape, k2_shape)
    hp, wp, ho, wo, n_grid, n, shifts1, cp, f1p = g1
    shifts2, f2p = g2[6], g2[8]
    f1, f2 = k1_shape[3], k2_shape[3]
    src, taps1 = _operands(x, k1, pads)
    taps2 = _taps(k2, f1p, f2p)
    mid = shifted_matmul(
        src,
        taps1,
        shifts1,
        n,
        bias=jnp.pad(b1, (0, f1p - f1)),
        relu=True,
        valid=(hp, wp, ho, wo, n_grid),
        margins=(front, back),
    )
    y = shifted_matmul(mid, taps2, shifts2, n, bias=jnp.pad(b2, (0, f2p - f2)))
    y = y[:n_grid].reshape(x_shape[0], hp, wp, f2p)[:, :ho, :wo, :f2]
    return y, (src, taps1, mid, taps2)


def _pair_bwd(pads, x_shape, k1_shape, k2_shape, res, dy):
    src, taps1, mid, taps2 = res
    g1, g2, front, _ = _pair_geometry(pads, x_shape, k1_shape, k2_shape)
    hp, wp, ho, wo, n_grid, n, shifts1, cp, f1p = g1
    shifts2, f2p = g2[6], g2[8]
    b, h, w, c = x_shape
    kh1, kw1, _, f1 = k1_shape
    kh2, kw2, _, f2 = k2_shape
    (lh, _), (lw, _) = pads
    top1, top2 = max(shifts1), max(shifts2)
    # the second conv: dy on its padded grid after a front pad (its input gradient's shifts),
    # and `front` rows more at the back, which that gradient's rows read up to
    dsrc2 = jnp.pad(_on_grid(dy, hp, wp, f2p), ((top2, n - n_grid + front), (0, 0)))
    dw2, db2 = shifted_gram(mid, dsrc2, (kh2, kw2, wp), offset=top2, sums=True, rows=n)
    # d mid at the second conv's padded position front + r, masked by the ReLU (mid > 0 there),
    # is the first conv's output gradient at its row r: written after the first conv's front pad
    dsrc1 = shifted_matmul(
        dsrc2,
        taps2.transpose(0, 2, 1),
        tuple(front + top2 - s for s in shifts2),
        n,
        gate=(mid, front),
        margins=(top1, 0),
    )
    dxp = shifted_matmul(dsrc1, taps1.transpose(0, 2, 1), tuple(top1 - s for s in shifts1), n)
    dx = dxp[:n_grid].reshape(b, hp, wp, cp)[:, lh : lh + ho, lw : lw + wo, :c]
    dw1, db1 = shifted_gram(src, dsrc1, (kh1, kw1, wp), offset=top1, sums=True, rows=n)
    dw1 = dw1.reshape(kh1, kw1, cp, f1p)[:, :, :c, :f1]
    dw2 = dw2.reshape(kh2, kw2, f1p, f2p)[:, :, :f1, :f2]
    dt = dy.dtype
    return (
        dx.astype(src.dtype),
        dw1.astype(taps1.dtype),
        db1[:f1].astype(dt),
        dw2.astype(taps2.dtype),
        db2[:f2].astype(dt),
    )


_pair.defvjp(_pair_fwd, _pair_bwd)
