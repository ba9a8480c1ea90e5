"""Networks of the model-free learner (paper Fig. 3), Flax Linen modules used only via init/apply.

    f(s | omega)          ConvEncoder (pixels) or StateEncoder (obs='state'): the latent phi_s
    g(phi_s | omega~)     ConvDecoder: the reconstruction s^ compared with s / 255 in L_rec (eq. 6)
    Q(phi_s, a | theta^Q) CriticHead: the critic's head on top of the shared encoder (eq. 7)
    mu(phi_s | theta^mu)  Actor: the deterministic policy, tanh output in [-1, 1]

Activations follow the Experiments section: every conv layer and every dense layer uses ReLU,
except the actor's output (tanh) and the critic's output (linear). The latent dense layer of f is
therefore ReLU too (phi_s >= 0). One exception is ours: the decoder's last conv (to RGB) is linear,
since a ReLU there gives no gradient to any pixel whose pre-activation falls below zero, and the
MSE of eq. 6 needs none. The `authors` preset takes their choices instead (config.authors): a
sigmoid output and a tanh hidden layer in the actor.

The paper's autoencoder has 7 conv + 2 dense layers; with `conv_features` of length 3 and
`decoder_features` of length 3 that is 3 encoder convs, 1 dense to phi, 1 dense from phi to a
feature map, 3 decoder convs and the output conv. All convs are zero-padded ("SAME").
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import chex
import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

from cmc_jax.config import AgentConfig, ConfigError


def preprocess(obs: jax.Array, dtype: jnp.dtype = jnp.float32) -> jax.Array:
    """Image s in [0, 255] (uint8) -> [0, 1] in `dtype`; float observations are only cast."""
    if jnp.issubdtype(obs.dtype, jnp.integer):
        return (obs.astype(jnp.float32) / 255.0).astype(dtype)
    return obs.astype(dtype)


def conv_output_sizes(size: int, strides: Sequence[int]) -> tuple[int, ...]:
    """Spatial size before each SAME conv and after the last: (size, ceil(size / s_1), ...)."""
    sizes = [size]
    for s in strides:
        sizes.append(-(-sizes[-1] // s))
    return tuple(sizes)


def decoder_strides(encoder_strides: Sequence[int], num_decoder_convs: int) -> tuple[int, ...]:
    """Strides of the decoder's convs (hidden ones then the output conv), mirroring the encoder.

    Decoder conv j undoes encoder conv n-1-j; the ones left over (when the decoder is deeper than
    the encoder) run at full resolution, so the output conv of the paper preset sees the whole
    image instead of upsampling into it.
    """
    n = len(encoder_strides)
    if num_decoder_convs < n:
        raise ConfigError(
            f"the decoder has {num_decoder_convs} convs (decoder_features + output conv) but must"
            f" mirror {n} encoder convs: give decoder_features at least {n - 1} entries"
        )
    mirrored = tuple(reversed(tuple(encoder_strides)))
    return mirrored + (1,) * (num_decoder_convs - n)


class ConvEncoder(nn.Module):
    """f(s | omega): convs (ReLU, SAME) -> flatten -> dense(dim(phi), ReLU). [B,H,W,C] -> [B,L].

    `dtype` is the convs' arithmetic (bfloat16 halves their memory traffic and uses the tensor
    cores' fast path); parameters stay float32 and phi is returned as float32.
    """

    features: Sequence[int]
    strides: Sequence[int]
    kernel_size: int
    latent_dim: int
    dtype: jnp.dtype = jnp.float32
    pack: int = 1
    """> 1: the stride-1 convs run on maps packed by space_to_depth (PackedConv), unpacked
    before the dense layer: the same network (AgentConfig.conv_pack)."""
    form: str = "xla"
    """How the convs are computed (CONV_FORMS; FormConv, or PackedConv's stride-1 conv when
    packed): the same network. Under vmap over runs, XLA's convs of per-run kernels are grouped
    convs, around which cuDNN adds layout transforms (12 calls, 147 us of a 1.68 ms acting step
    of 20 authors runs on an H200); 'im2col' and 'pallas' batch over runs without them."""

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        x = preprocess(obs, self.dtype)
        k = (self.kernel_size, self.kernel_size)
        p = self.pack
        if p > 1:
            check_pack(p, self.strides, x.shape[1:3])
            x = space_to_depth(x, p)
        for i, (f, s) in enumerate(zip(self.features, self.strides, strict=True)):
            if p > 1:  # named as nn.Conv's own would be: the parameters of the plain network
                conv = PackedConv(f, self.kernel_size, p, self.dtype, self.form, name=f"Conv_{i}")
                x = nn.relu(conv(x))
            elif self.form != "xla":
                x = nn.relu(
                    FormConv(f, self.kernel_size, s, self.dtype, self.form, name=f"Conv_{i}")(x)
                )
            else:
                x = nn.relu(nn.Conv(f, k, strides=(s, s), padding="SAME", dtype=self.dtype)(x))
        if p > 1:
            x = depth_to_space(x, p)
        x = x.reshape(x.shape[0], -1)
        return nn.relu(nn.Dense(self.latent_dim, dtype=self.dtype)(x)).astype(jnp.float32)


class StateEncoder(nn.Module):
    """f(s | omega) for obs='state': dense(state_hidden, ReLU) -> dense(dim(phi), ReLU)."""

    hidden: int
    latent_dim: int

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        x = nn.relu(nn.Dense(self.hidden)(preprocess(obs)))
        return nn.relu(nn.Dense(self.latent_dim)(x))


def subpixel_kernel(kernel: jax.Array, stride: int) -> tuple[jax.Array, tuple[int, int]]:
    """The kernel that computes nearest-neighbour upsampling by `stride` followed by a SAME conv
    with `kernel` [k, k, C, F] as ONE conv at the low resolution, followed by depth-to-space.

    Output pixel (s i + a, s j + b) of the upsampled conv reads input row s i + a + du - lo for
    tap du (lo = (k - 1) // 2 is SAME's leading pad), which lies in low-resolution row
    i + floor((a + du - lo) / s): so phase (a, b) is a conv of the low-resolution map whose taps
    are sums of the taps of `kernel` that land on the same low-resolution pixel. Zero padding
    agrees too (a high-resolution row is outside the image exactly when its low row is). Returns
    the kernel [k', k', C, s * s * F], output channels ordered (a, b, f), and the (before, after)
    padding of the low-resolution input (the low offsets span -before .. after).
    """
    k, s = kernel.shape[0], stride
    lo = (k - 1) // 2
    m = (np.arange(s)[:, None] + np.arange(k)[None, :] - lo) // s  # [phase, tap] -> low offset
    m_min, m_max = int(m.min()), int(m.max())
    select = np.zeros((s, k, m_max - m_min + 1), np.float32)  # [phase, tap, low tap]
    for a in range(s):
        for du in range(k):
            select[a, du, m[a, du] - m_min] = 1.0
    w = jnp.einsum("aut,bvw,uvcf->twcabf", select, select, kernel)
    kp, c, f = w.shape[0], kernel.shape[2], kernel.shape[3]
    return w.reshape(kp, kp, c, s * s * f), (-m_min, m_max)


def depth_to_space(x: jax.Array, s: int) -> jax.Array:
    """[B, H, W, s * s * F] with channels ordered (a, b, f) -> [B, s H, s W, F]."""
    b, h, w, c = x.shape
    x = x.reshape(b, h, w, s, s, c // (s * s))
    return x.transpose(0, 1, 3, 2, 4, 5).reshape(b, h * s, w * s, c // (s * s))


def space_to_depth(x: jax.Array, s: int) -> jax.Array:
    """[B, s H, s W, C] -> [B, H, W, s * s * C] with channels ordered (a, b, c): the inverse of
    `depth_to_space`."""
    b, h, w, c = x.shape
    x = x.reshape(b, h // s, s, w // s, s, c)
    return x.transpose(0, 1, 3, 2, 4, 5).reshape(b, h // s, w // s, s * s * c)


def packed_kernel(kernel: jax.Array, pack: int) -> tuple[jax.Array, tuple[int, int]]:
    """The kernel that computes a stride-1 SAME conv with `kernel` [k, k, C, F] on maps packed by
    `space_to_depth(x, pack)`: [k', k', p^2 C, p^2 F], input and output channels ordered (a, b, c)
    and (a, b, f), and the (before, after) padding of the packed map.

    Output pixel (p i + a) reads input row p i + a + du - lo for tap du (lo = (k - 1) // 2, SAME's
    leading pad): packed row i + floor((a + du - lo) / p), phase (a + du - lo) mod p. So each
    packed tap is a [p^2 C, p^2 F] block holding the taps of `kernel` that land there, zeros
    elsewhere: the same function, p^2 times the FLOPs, and channel counts p^2 times larger (the
    authors' 3-16 channels become 12-64 at p = 2). Zero padding agrees too where p divides H
    and W (a row outside the image lies in a packed row outside the packed map).
    """
    k, p = kernel.shape[0], pack
    lo = (k - 1) // 2
    shift = np.arange(p)[:, None] + np.arange(k)[None, :] - lo  # [out phase, tap]
    m, r = shift // p, shift % p  # packed offset, input phase
    m_min, m_max = int(m.min()), int(m.max())
    select = np.zeros((p, k, m_max - m_min + 1, p), np.float32)  # [a, tap, packed tap, in phase]
    for a in range(p):
        for du in range(k):
            select[a, du, m[a, du] - m_min, r[a, du]] = 1.0
    w = jnp.einsum("aumr,bvns,uvcf->mnrscabf", select, select, kernel)
    kp, c, f = w.shape[0], kernel.shape[2], kernel.shape[3]
    return w.reshape(kp, kp, p * p * c, p * p * f), (-m_min, m_max)


def _conv(x: jax.Array, w: jax.Array, pads, dtype, stride: int = 1) -> jax.Array:
    """lax's NHWC conv with an HWIO kernel and `pads` ((before, after) per axis), in `dtype`."""
    return jax.lax.conv_general_dilated(
        x.astype(dtype),
        w.astype(dtype),
        window_strides=(stride, stride),
        padding=tuple(pads),
        dimension_numbers=("NHWC", "HWIO", "NHWC"),
    )


class PackedConv(nn.Module):
    """A k x k stride-1 SAME conv of `features` filters (nn.Conv's parameters: kernel
    [k, k, C, F], bias [F]), applied to a map packed by `space_to_depth(x, pack)` and returning
    the packed result: one conv with `packed_kernel`, the bias repeated per phase. pack = 1 is
    the plain conv. AgentConfig.conv_pack says why."""

    features: int
    kernel_size: int
    pack: int
    dtype: jnp.dtype = jnp.float32
    form: str = "xla"
    """How its stride-1 conv is computed (CONV_FORMS): the same function."""

    @nn.compact
    def __call__(self, x: jax.Array, first=None) -> jax.Array:
        """first: (kernel, pads, bias) of a stride-1 conv to run on x before this one, with a
        ReLU between (UpsampleConv's `defer`): both as one pallas_conv.conv_pair where the form
        is 'pallas' and they fit it, else one after the other."""
        k, p = self.kernel_size, self.pack
        c = (x.shape[-1] if first is None else first[0].shape[-1]) // (p * p)
        kernel, bias = conv_params(self, k, c, self.features)
        w, pads = packed_kernel(kernel, p)
        b = jnp.tile(bias, p * p)
        if first is None:
            return conv_in_form(x, w, 1, (pads, pads), self.dtype, self.form, b)
        w1, pads1, b1 = first
        if self.form == "pallas" and pads1 == (pads, pads):
            from cmc_jax import pallas_conv

            dt = self.dtype
            shapes = (x.shape, w1.shape, w.shape)
            if pallas_conv.pair_fits(pads1, *shapes):
                return pallas_conv.conv_pair(
                    x.astype(dt), w1.astype(dt), b1, w.astype(dt), b, pads1
                )
        x = nn.relu(conv_in_form(x, w1, 1, pads1, self.dtype, self.form, b1))
        return conv_in_form(x, w, 1, (pads, pads), self.dtype, self.form, b)


def conv_settings(
    cfg: AgentConfig, hw: Sequence[int], backend: str | None = None
) -> tuple[str, int]:
    """The autoencoder's compute dtype and conv pack for images of height and width `hw` on
    `backend` (default: JAX's): the config's values, with 'auto' resolved to what measured
    fastest there: bfloat16 and a pack of 2 on a GPU (2 where the convs are stride-1 and 2
    divides H and W, else 1), float32 and 1 elsewhere (AgentConfig.compute_dtype, conv_pack)."""
    gpu = (backend or jax.default_backend()) == "gpu"
    dtype = cfg.compute_dtype
    if dtype == "auto":
        dtype = "bfloat16" if gpu else "float32"
    pack = cfg.conv_pack
    if pack == "auto":
        pack = 2 if gpu and pack_problem(2, cfg.conv_strides, hw) is None else 1
    return dtype, pack


def s2d_setting(cfg: AgentConfig, backend: str | None = None) -> bool:
    """AgentConfig.conv_s2d on `backend` (default: JAX's), 'auto' resolved: on a GPU, where it
    measured faster (the space-to-depth forms of a strided autoencoder's 3-channel convs), off
    elsewhere (on the 2-core CPU the first conv as space-to-depth took 2.8 ms against 1.0 alone,
    the fast update within the noise, BENCHMARKS.md)."""
    if cfg.conv_s2d == "auto":
        return (backend or jax.default_backend()) == "gpu"
    return bool(cfg.conv_s2d)


def conv_form_setting(cfg: AgentConfig, backend: str | None = None, runs: int | None = None) -> str:
    """AgentConfig.conv_form on `backend` (default: JAX's), 'auto' resolved: 'pallas' on a GPU
    for a strided encoder that learns every step (the `fast` preset, where 5 seeds under vmap in
    Pallas's form measured 1.32-1.88x faster than under map with XLA's convs), else 'xla'.
    `runs`, where the caller knows how many runs share the program (the runner does): one run
    alone has nothing for vmap to batch, and learned 1.06x faster in XLA's form (H200), so
    'auto' gives it 'xla'; None (a network built without its program) counts as several."""
    if cfg.conv_form != "auto":
        return cfg.conv_form
    gpu = (backend or jax.default_backend()) == "gpu"
    strided = max(cfg.conv_strides, default=1) > 1
    several = runs is None or runs > 1
    return "pallas" if gpu and strided and cfg.learn_every == "step" and several else "xla"


def encoder_form(cfg: AgentConfig, backend: str | None = None) -> str:
    """The learning phase's encoder's conv form on `backend`: 'pallas' (conv_form_setting), else
    conv_s2d's, 's2d' or 'xla'."""
    if conv_form_setting(cfg, backend) == "pallas":
        return "pallas"
    return "s2d" if s2d_setting(cfg, backend) else "xla"


def act_form_setting(cfg: AgentConfig, backend: str | None = None) -> str:
    """AgentConfig.act_conv_form on `backend` (default: JAX's), 'auto' resolved: 'pallas' on a
    GPU for a stride-1 encoder (where it measured faster: the authors preset's acting step of 20
    runs under vmap), else 'encoder': the learning phase's own form (encoder_form), which is
    what 'encoder' resolves to."""
    if cfg.act_conv_form not in ("auto", "encoder"):
        return cfg.act_conv_form
    gpu = (backend or jax.default_backend()) == "gpu"
    if cfg.act_conv_form == "auto" and gpu and set(cfg.conv_strides) == {1}:
        return "pallas"
    return encoder_form(cfg, backend)


def pack_problem(pack: int, strides: Sequence[int], hw: Sequence[int]) -> str | None:
    """Why maps cannot be packed by `pack` (stride-1 convs, p dividing H and W), or None."""
    if pack < 1:
        return f"conv_pack must be >= 1, got {pack}"
    if pack == 1:
        return None
    if set(strides) != {1}:
        return f"conv_pack {pack} needs stride-1 convs, got conv_strides {strides}"
    if any(d % pack for d in hw):
        return f"conv_pack {pack} must divide the image's height and width {hw}"
    return None


def check_pack(pack: int, strides: Sequence[int], hw: Sequence[int]) -> None:
    """Raise ConfigError unless maps can be packed by `pack` (pack_problem)."""
    problem = pack_problem(pack, strides, hw)
    if problem is not None:
        raise ConfigError(problem)


def conv_params(module: nn.Module, k: int, c: int, f: int) -> tuple[jax.Array, jax.Array]:
    """A k x k conv's parameters as nn.Conv makes them (kernel [k, k, c, f] by LeCun normal,
    bias [f] zeros), so that a conv computed another way keeps the plain network's parameters."""
    kernel = module.param("kernel", nn.initializers.lecun_normal(), (k, k, c, f))
    return kernel, module.param("bias", nn.initializers.zeros_init(), (f,))


class UpsampleConv(nn.Module):
    """Nearest-neighbour upsampling by `stride`, then a k x k SAME conv: the decoder's 'repeat'.

    Computed without the upsampled input: one conv at the low resolution with stride^2 times the
    output channels (`subpixel_kernel`), then depth-to-space. Same function, same parameters
    (a plain conv's kernel [k, k, C, F] and bias [F]) and same FLOPs as upsampling first, but the
    input the conv reads (and its gradient writes) is stride^2 times smaller. Stride 1 is a
    plain conv. `materialize=True` upsamples first instead (what 'repeat' did until 2026-12-17;
    the benchmark's A/B and the exactness test use it).
    """

    features: int
    kernel_size: int
    stride: int
    dtype: jnp.dtype = jnp.float32
    materialize: bool = False
    form: str = "xla"
    """How its conv is computed (CONV_FORMS): the same function."""
    packed_out: bool = False
    """Return the map packed by space_to_depth(., stride) (the conv's output before
    depth-to-space, the bias repeated per phase): for a next conv that runs packed."""
    defer: bool = False
    """With packed_out: return (kernel, pads, bias) of the stride-1 conv it would run on x,
    not its output, for the next PackedConv's `first` (one pallas_conv.conv_pair of both)."""

    @nn.compact
    def __call__(self, x: jax.Array):
        k, s = self.kernel_size, self.stride
        kernel, bias = conv_params(self, k, x.shape[-1], self.features)
        subpixel = s > 1 and not self.materialize
        if self.defer and not (subpixel and self.packed_out):
            raise ValueError(
                "UpsampleConv(defer=True) needs stride > 1, packed_out, not materialize"
            )
        if subpixel:
            w, pads = subpixel_kernel(kernel, s)
            if self.defer:
                return w, (pads, pads), jnp.tile(bias, s * s)
        else:
            if s > 1:
                x = jnp.repeat(jnp.repeat(x, s, axis=1), s, axis=2)
            w, pads = kernel, ((k - 1) // 2, k - 1 - (k - 1) // 2)  # SAME
        if not subpixel or self.packed_out:  # the bias straight on the conv's output
            b = jnp.tile(bias, s * s) if subpixel else bias
            return conv_in_form(x, w, 1, (pads, pads), self.dtype, self.form, b)
        if self.form == "pallas":  # the bias per phase, into the kernels, before depth-to-space
            b = jnp.tile(bias, s * s)
            return depth_to_space(conv_in_form(x, w, 1, (pads, pads), self.dtype, self.form, b), s)
        y = conv_in_form(x, w, 1, (pads, pads), self.dtype, self.form)
        return depth_to_space(y, s) + bias.astype(self.dtype)


class ConvDecoder(nn.Module):
    """g(phi | omega~): dense (ReLU) to the encoder's last feature map, then convs to the image.

    Strided layers upsample by their stride, then crop to the size the encoder saw at that depth,
    so the output is exactly `image_shape` for any H, W (e.g. 84 -> 42 -> 21 -> 11 -> 22 cropped
    to 21): `upsample="transpose"` by a transposed conv (SAME gives size * stride), "repeat" by
    nearest-neighbour upsampling and a conv (UpsampleConv, computed as one low-resolution conv
    and depth-to-space). The output conv is linear (module docstring). [B,L] -> [B,H,W,C].
    """

    image_shape: tuple[int, int, int]
    encoder_features: Sequence[int]
    encoder_strides: Sequence[int]
    features: Sequence[int]
    kernel_size: int
    dtype: jnp.dtype = jnp.float32
    upsample: str = "transpose"
    output: str = "linear"
    """The last conv's activation: 'linear' (module docstring) or 'sigmoid' (the authors')."""
    materialize: bool = False
    """'repeat' only: build the upsampled map before each conv (UpsampleConv), for A/Bs."""
    pack: int = 1
    """> 1: the convs (all stride 1) run on the map packed by space_to_depth (PackedConv),
    unpacked after the last: the same network (AgentConfig.conv_pack)."""
    form: str = "xla"
    """How its convs are computed (CONV_FORMS; UpsampleConv, or PackedConv's stride-1 convs when
    packed, where 'repeat' and 'transpose' are one network): the same network. Unpacked, the
    'transpose' decoder keeps XLA's convs."""
    pack_output: bool = False
    """'repeat' only: where the last hidden conv upsamples by s to the image's size, keep its
    output packed by s (the low-resolution conv's own output) and run the output conv there
    (PackedConv), unpacking only its 3 channels: the same network, without depth-to-space of
    the full-resolution hidden map."""

    @nn.compact
    def __call__(self, phi: jax.Array) -> jax.Array:
        h, w, c = self.image_shape
        heights = conv_output_sizes(h, self.encoder_strides)
        widths = conv_output_sizes(w, self.encoder_strides)
        c0 = self.encoder_features[-1] if self.encoder_features else c
        x = nn.relu(nn.Dense(heights[-1] * widths[-1] * c0, dtype=self.dtype)(phi))
        x = x.reshape(phi.shape[0], heights[-1], widths[-1], c0)
        out_features = tuple(self.features) + (c,)
        strides = decoder_strides(self.encoder_strides, len(out_features))
        n = len(self.encoder_strides)
        k = (self.kernel_size, self.kernel_size)
        p = self.pack
        if p > 1:
            check_pack(p, strides, (h, w))
            x = space_to_depth(x, p)
        last = len(out_features) - 1
        packed_by = 1  # > 1: x is the map packed by it (pack_output)
        first = None  # the last conv's input conv, deferred to run with it (_pair_on)
        for j, (f, s) in enumerate(zip(out_features, strides, strict=True)):
            name = f"Conv_{j}"  # as nn.Conv's own would be: the parameters of a plain conv
            if p > 1:  # every stride is 1 here: 'repeat' and 'transpose' are one network
                x = PackedConv(f, self.kernel_size, p, self.dtype, self.form, name=name)(x)
            elif packed_by > 1:  # the output conv on the packed map (pack_output)
                # in the decoder's form, but XLA's conv for im2col (as BENCHMARKS.md's rows ran)
                form = "xla" if self.form == "im2col" else self.form
                conv = PackedConv(f, self.kernel_size, packed_by, self.dtype, form, name=name)
                x = conv(x, first)
            elif self.upsample == "repeat":
                packed_out = (
                    self.pack_output
                    and not self.materialize
                    and j == last - 1
                    and s > 1
                    and strides[last] == 1
                    and (h, w) == (s * x.shape[1], s * x.shape[2])
                )
                defer = packed_out and self.form == "pallas" and _pair_on()
                conv = UpsampleConv(
                    f,
                    self.kernel_size,
                    s,
                    self.dtype,
                    self.materialize,
                    self.form,
                    packed_out,
                    defer,
                    name=name,
                )
                if defer:  # the ReLU too: PackedConv runs both convs
                    first = conv(x)
                    packed_by = s
                    continue
                x = conv(x)
                packed_by = s if packed_out else 1
            elif s == 1:
                x = nn.Conv(f, k, padding="SAME", dtype=self.dtype)(x)
            else:
                x = nn.ConvTranspose(f, k, strides=(s, s), padding="SAME", dtype=self.dtype)(x)
            if s != 1 and packed_by == 1:
                x = x[:, : heights[n - 1 - j], : widths[n - 1 - j]]
            if j < last:
                x = nn.relu(x)
        if packed_by > 1:
            x = depth_to_space(x, packed_by)
        if p > 1:
            x = depth_to_space(x, p)
        if self.output == "sigmoid":
            x = nn.sigmoid(x)
        return x.astype(jnp.float32)


class CriticHead(nn.Module):
    """Q(phi, a | theta^Q): concat -> dense(hidden, ReLU) -> dense(1, linear). -> [B]."""

    hidden: int

    @nn.compact
    def __call__(self, phi: jax.Array, action: jax.Array) -> jax.Array:
        x = jnp.concatenate([phi, action], axis=-1)
        x = nn.relu(nn.Dense(self.hidden)(x))
        return nn.Dense(1)(x)[..., 0]


class Actor(nn.Module):
    """mu(phi | theta^mu): dense(hidden, ReLU or tanh) -> dense(dim(A), tanh). [B,L] -> [B,A]."""

    hidden: int
    action_size: int
    activation: str = "relu"

    @nn.compact
    def __call__(self, phi: jax.Array) -> jax.Array:
        act = nn.relu if self.activation == "relu" else jnp.tanh
        x = act(nn.Dense(self.hidden)(phi))
        return jnp.tanh(nn.Dense(self.action_size)(x))


@dataclasses.dataclass(frozen=True)
class Networks:
    """The modules of one agent; `decoder` is None in state mode (no L_rec)."""

    encoder: nn.Module
    decoder: ConvDecoder | None
    critic: CriticHead
    actor: Actor
    obs_shape: tuple[int, ...]
    latent_dim: int
    action_size: int
    act_encoder: nn.Module | None = None
    """The encoder the acting step runs (AgentConfig.act_conv_form): `encoder` with its convs
    in another form, the same parameters. None: `encoder` itself."""


def make_networks(cfg: AgentConfig, obs_shape: Sequence[int], action_size: int) -> Networks:
    """Build f, g, Q, mu. obs_shape (H, W, C) is an image, (n,) a state vector (no decoder)."""
    obs_shape = tuple(int(d) for d in obs_shape)
    act_encoder = None
    if len(obs_shape) == 3:
        dtype_name, pack = conv_settings(cfg, obs_shape[:2])
        dtype = jnp.dtype(dtype_name)
        check_pack(pack, cfg.conv_strides, obs_shape[:2])
        form = encoder_form(cfg)
        encoder = ConvEncoder(
            cfg.conv_features,
            cfg.conv_strides,
            cfg.kernel_size,
            cfg.latent_dim,
            dtype,
            pack,
            form=form,
        )
        act_form = act_form_setting(cfg)
        if act_form != encoder.form:
            act_encoder = encoder.clone(form=act_form)
        decoder = ConvDecoder(
            image_shape=obs_shape,
            encoder_features=cfg.conv_features,
            encoder_strides=cfg.conv_strides,
            features=cfg.decoder_features,
            kernel_size=cfg.kernel_size,
            dtype=dtype,
            upsample=cfg.decoder_upsample,
            output=cfg.decoder_output,
            pack=pack,
            form="pallas" if form == "pallas" else "xla",
            pack_output=form in ("s2d", "pallas"),
        )
        # Raise a bad decoder depth here rather than at the first trace, deep inside jit.
        decoder_strides(cfg.conv_strides, len(cfg.decoder_features) + 1)
    elif len(obs_shape) == 1:
        encoder = StateEncoder(cfg.state_hidden, cfg.latent_dim)
        decoder = None
    else:
        raise ConfigError(f"obs_shape must be (H, W, C) or (n,), got {obs_shape}")
    return Networks(
        encoder=encoder,
        decoder=decoder,
        critic=CriticHead(cfg.critic_hidden),
        actor=Actor(cfg.actor_hidden, action_size, cfg.actor_activation),
        obs_shape=obs_shape,
        latent_dim=cfg.latent_dim,
        action_size=action_size,
        act_encoder=act_encoder,
    )


def param_count(params: chex.ArrayTree) -> int:
    """Number of scalars in a parameter pytree."""
    return sum(math.prod(x.shape) for x in jax.tree.leaves(params))


def conv_s2d(x: jax.Array, kernel: jax.Array, stride: int, pads, dtype, inner=None) -> jax.Array:
    """A k x k NHWC conv of stride s with `pads` ((before, after) of the rows, then of the
    columns), computed as a stride-1 VALID conv of the padded map packed by
    space_to_depth(., s) with a kernel of ceil(k / s) taps [k', k', s^2 C, F] (tap (m, n), phase
    (a, b) holds kernel[s m + a, s n + b], zeros past k): the same function, the input's
    channels s^2 times more (a 3-channel image becomes 12). The padded map is cut or
    zero-extended to s (out - 1 + k') rows and columns, which is every one the conv reads.
    `inner` computes the stride-1 conv (default: lax's, `_conv`)."""
    k, s = kernel.shape[0], stride
    kp = -(-k // s)
    cfg = [(0, 0, 0)]
    for d, (lo, hi) in zip(x.shape[1:3], pads, strict=True):
        out = (d + lo + hi - k) // s + 1
        cfg.append((lo, s * (out - 1 + kp) - d - lo, 0))
    x = jax.lax.pad(x.astype(dtype), jnp.zeros((), dtype), cfg + [(0, 0, 0)])
    w = jnp.pad(kernel, ((0, s * kp - k), (0, s * kp - k), (0, 0), (0, 0)))
    c, f = kernel.shape[2], kernel.shape[3]
    w = w.reshape(kp, s, kp, s, c, f).transpose(0, 2, 1, 3, 4, 5).reshape(kp, kp, s * s * c, f)
    return (inner or _conv)(space_to_depth(x, s), w, ((0, 0), (0, 0)), dtype)


def conv_patches(x: jax.Array, kernel: jax.Array, stride: int, pads, dtype) -> jax.Array:
    """The same conv as `conv_s2d` computed as one matmul: the k^2 shifted, strided views of the
    padded map side by side (im2col, [B, H', W', k^2 C], order (u, v, c)) times the kernel
    reshaped to [k^2 C, F]."""
    k, s = kernel.shape[0], stride
    x = jnp.pad(x.astype(dtype), ((0, 0), *pads, (0, 0)))
    ho, wo = ((d - k) // s + 1 for d in x.shape[1:3])
    cols = [
        x[:, u : u + s * (ho - 1) + 1 : s, v : v + s * (wo - 1) + 1 : s, :]
        for u in range(k)
        for v in range(k)
    ]
    w = kernel.reshape(-1, kernel.shape[-1]).astype(dtype)
    return jnp.concatenate(cols, axis=-1) @ w


CONV_FORMS = ("xla", "s2d", "im2col", "pallas", "padded")
"""How a conv is computed (the same function each): 'xla' (lax's conv: cuDNN on a GPU), 's2d'
(strided convs: a stride-1 conv of the map packed by space-to-depth, conv_s2d), 'im2col' (one
matmul of the shifted views, conv_patches), 'pallas' (stride-1 convs as Pallas kernels of
shifted matmuls, pallas_conv) or 'padded' (lax's conv with its channel counts padded with zeros
to multiples of CHANNEL_MULTIPLE, padded_conv). 'pallas' and 'padded' run strided convs as
conv_s2d does, with their own stride-1 conv."""

CHANNEL_MULTIPLE = 8
"""'padded': a channel multiple cuDNN's bf16 tensor-core kernels take, which it otherwise pads
to itself in a pass of its own (nhwcAddPaddingKernel: 13 calls, 121 us of the authors update's
2.4 ms of kernels on an H200, whose 3-channel maps are packed to 12; 9 calls in the fast one)."""


def padded_conv(x: jax.Array, w: jax.Array, pads, dtype, stride: int = 1) -> jax.Array:
    """`_conv` with x's channels and w's input and output channels padded with zeros to
    multiples of CHANNEL_MULTIPLE, the output cut back: the same function, where XLA can fuse the
    pad into the op that writes x and the cut into the one that reads the output."""
    m = CHANNEL_MULTIPLE
    c, f = w.shape[2], w.shape[3]
    dc, df = -c % m, -f % m
    if dc:
        x = jnp.pad(x, ((0, 0), (0, 0), (0, 0), (0, dc)))
    if dc or df:
        w = jnp.pad(w, ((0, 0), (0, 0), (0, dc), (0, df)))
    y = _conv(x, w, pads, dtype, stride)
    return y[..., :f] if df else y


def _pallas_conv(
    x: jax.Array, w: jax.Array, pads, dtype, stride: int = 1, bias: jax.Array | None = None
) -> jax.Array:
    """`_conv`'s stride-1 conv computed by pallas_conv.conv (imported here: Pallas only for the
    runs that ask for it), plus `bias` if given (pallas_conv.FUSED_BIAS: its gradient from the
    kernels' pass)."""
    from cmc_jax import pallas_conv

    if stride != 1:
        raise ValueError("_pallas_conv is stride 1: strided convs go through conv_s2d")
    return pallas_conv.conv(x.astype(dtype), w.astype(dtype), pads, bias)


def _pair_on() -> bool:
    """pallas_conv.PAIR (imported here: Pallas only for the runs that ask for it)."""
    from cmc_jax import pallas_conv

    return pallas_conv.PAIR


def conv_in_form(
    x, kernel, stride: int, pads, dtype, form: str, bias: jax.Array | None = None
) -> jax.Array:
    """The NHWC conv of `kernel` [k, k, C, F] with `stride` and `pads` (per axis), in `form`,
    plus `bias` [F] (cast to dtype) if given: added after the conv, or in 'pallas' handed to
    its kernels (the same sum; pallas_conv.FUSED_BIAS says where its gradient comes from)."""
    if form == "pallas":

        def inner(x, w, pads, dtype):
            return _pallas_conv(x, w, pads, dtype, bias=bias)

        if stride > 1:
            return conv_s2d(x, kernel, stride, pads, dtype, inner=inner)
        return inner(x, kernel, pads, dtype)
    if form == "im2col":
        y = conv_patches(x, kernel, stride, pads, dtype)
    elif form == "s2d" and stride > 1:
        y = conv_s2d(x, kernel, stride, pads, dtype)
    elif form == "padded":
        if stride > 1:
            y = conv_s2d(x, kernel, stride, pads, dtype, inner=padded_conv)
        else:
            y = padded_conv(x, kernel, pads, dtype)
    elif form not in CONV_FORMS:
        raise ConfigError(f"conv form must be one of {CONV_FORMS}, got {form!r}")
    else:
        y = _conv(x, kernel, pads, dtype, stride)
    return y if bias is None else y + bias.astype(dtype)


class FormConv(nn.Module):
    """nn.Conv(features, (k, k), strides=(s, s), padding='SAME', dtype) computed in `form`
    (conv_in_form): the same parameters (kernel [k, k, C, F], bias [F], nn.Conv's initialisers)
    and function, for the encoder's A/B of its strided convs."""

    features: int
    kernel_size: int
    stride: int
    dtype: jnp.dtype = jnp.float32
    form: str = "xla"

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        k, s = self.kernel_size, self.stride
        kernel, bias = conv_params(self, k, x.shape[-1], self.features)
        pads = jax.lax.padtype_to_pads(x.shape[1:3], (k, k), (s, s), "SAME")  # nn.Conv's
        return conv_in_form(x, kernel, s, pads, self.dtype, self.form, bias)
