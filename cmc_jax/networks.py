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

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        x = preprocess(obs, self.dtype)
        k = (self.kernel_size, self.kernel_size)
        for f, s in zip(self.features, self.strides, strict=True):
            x = nn.relu(nn.Conv(f, k, strides=(s, s), padding="SAME", dtype=self.dtype)(x))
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


class ConvDecoder(nn.Module):
    """g(phi | omega~): dense (ReLU) to the encoder's last feature map, then convs to the image.

    Strided layers are transposed convs (SAME gives size * stride) cropped to the size the encoder
    saw at that depth, so the output is exactly `image_shape` for any H, W (e.g. 84 -> 42 -> 21 ->
    11 -> 22 cropped to 21). The output conv is linear (module docstring). [B,L] -> [B,H,W,C].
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
        for j, (f, s) in enumerate(zip(out_features, strides, strict=True)):
            if s == 1:
                x = nn.Conv(f, k, padding="SAME", dtype=self.dtype)(x)
            else:
                if self.upsample == "repeat":
                    x = jnp.repeat(jnp.repeat(x, s, axis=1), s, axis=2)
                    x = nn.Conv(f, k, padding="SAME", dtype=self.dtype)(x)
                else:
                    x = nn.ConvTranspose(f, k, strides=(s, s), padding="SAME", dtype=self.dtype)(x)
                x = x[:, : heights[n - 1 - j], : widths[n - 1 - j]]
            if j < len(out_features) - 1:
                x = nn.relu(x)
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


def make_networks(cfg: AgentConfig, obs_shape: Sequence[int], action_size: int) -> Networks:
    """Build f, g, Q, mu. obs_shape (H, W, C) is an image, (n,) a state vector (no decoder)."""
    obs_shape = tuple(int(d) for d in obs_shape)
    if len(obs_shape) == 3:
        dtype = jnp.dtype(cfg.compute_dtype)
        encoder = ConvEncoder(
            cfg.conv_features, cfg.conv_strides, cfg.kernel_size, cfg.latent_dim, dtype
        )
        decoder = ConvDecoder(
            image_shape=obs_shape,
            encoder_features=cfg.conv_features,
            encoder_strides=cfg.conv_strides,
            features=cfg.decoder_features,
            kernel_size=cfg.kernel_size,
            dtype=dtype,
            upsample=cfg.decoder_upsample,
            output=cfg.decoder_output,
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
    )


def param_count(params: chex.ArrayTree) -> int:
    """Number of scalars in a parameter pytree."""
    return sum(math.prod(x.shape) for x in jax.tree.leaves(params))
