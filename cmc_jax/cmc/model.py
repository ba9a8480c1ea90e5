"""Latent dynamics model (P_hat, R_hat) of the model-based planner and its loss L_model (eq. 3).

The model maps a latent state encoding phi_s and an action a to the next encoding P_hat(phi_s, a)
and the extrinsic reward R_hat(phi_s, a). As in the paper's Experiments section it is one hidden
layer of tanh units over concat(phi_s, a) followed by two linear output layers (dim(phi) units for
P_hat, 1 for R_hat); both heads share the hidden layer.

The model is trained on latents from the *current* encoder f with gradients stopped: the phi stored
with a transition (Algorithm 1 line 24) goes stale as the encoder learns, so the caller re-encodes
s_i and s_{i+1} of each minibatch and passes `jax.lax.stop_gradient(f(s))`. The model loss never
moves the encoder.
"""

from __future__ import annotations

import dataclasses

import chex
import jax
import jax.numpy as jnp
import optax
from flax import linen as nn
from flax import struct

from cmc_jax import optim
from cmc_jax.config import CMCConfig

Params = chex.ArrayTree


class _DynamicsNet(nn.Module):
    """Hidden tanh layer shared by the linear heads P_hat (next latent) and R_hat (reward)."""

    hidden: int
    latent_dim: int
    bounded: bool = False

    @nn.compact
    def __call__(self, phi: jax.Array, a: jax.Array) -> tuple[jax.Array, jax.Array]:
        h = nn.tanh(nn.Dense(self.hidden, name="hidden")(jnp.concatenate([phi, a], axis=-1)))
        phi_next = nn.Dense(self.latent_dim, name="P_hat")(h)
        r = nn.Dense(1, name="R_hat")(h)[..., 0]
        if self.bounded:  # the authors' heads: sigmoid next latent, tanh reward
            return nn.sigmoid(phi_next), jnp.tanh(r)
        return phi_next, r


@dataclasses.dataclass(frozen=True)
class LatentModel:
    """The dynamics model theta^{P_hat}, theta^{R_hat} as an init/apply pair.

    Frozen and hashable, so it can be a static argument of `jax.jit`.
    """

    latent_dim: int
    action_size: int
    hidden: int
    bounded: bool = False
    """Heads: linear (the paper) or sigmoid P_hat / tanh R_hat (CMCConfig.model_heads)."""

    @property
    def _net(self) -> _DynamicsNet:
        return _DynamicsNet(hidden=self.hidden, latent_dim=self.latent_dim, bounded=self.bounded)

    def init(self, key: jax.Array) -> Params:
        """Fresh parameters (Algorithm 1 line 3)."""
        return self._net.init(key, jnp.zeros(self.latent_dim), jnp.zeros(self.action_size))

    def apply(self, params: Params, phi: jax.Array, a: jax.Array) -> tuple[jax.Array, jax.Array]:
        """(P_hat(phi, a), R_hat(phi, a)).

        phi: [..., latent_dim], a: [..., action_size] with the same leading shape (none for one
        example). Returns phi_next_hat [..., latent_dim] and r_hat [...] (the 1-unit head squeezed).
        """
        chex.assert_rank(phi, {1, 2})
        chex.assert_equal_rank([phi, a])
        chex.assert_equal_shape_prefix([phi, a], phi.ndim - 1)
        chex.assert_axis_dimension(phi, -1, self.latent_dim)
        chex.assert_axis_dimension(a, -1, self.action_size)
        return self._net.apply(params, phi, a)


def make_model(cfg: CMCConfig, latent_dim: int, action_size: int) -> LatentModel:
    """The paper's model: cfg.model_hidden tanh units (64), heads of latent_dim and 1 units."""
    return LatentModel(
        latent_dim=latent_dim,
        action_size=action_size,
        hidden=cfg.model_hidden,
        bounded=cfg.model_heads == "bounded",
    )


def prediction_error(
    model: LatentModel,
    params: Params,
    phi: jax.Array,
    a: jax.Array,
    phi_next: jax.Array,
    r_ext: jax.Array,
    norm: str = "squared",
) -> jax.Array:
    """e^prd = ||P_hat(phi, a) - phi'||^2 + (R_hat(phi, a) - r^ext)^2, per sample ('squared'), or
    ||P_hat(phi, a) - phi'|| + |R_hat(phi, a) - r^ext| ('norm', the authors' cmc.py).

    The squared one is the term under the sum of L_model (eq. 3) and under the moving average
    <e^prd_t> (eq. 9). One example (phi [latent_dim], r_ext []) gives a scalar; a batch [n, ...]
    gives [n]. `a` is in the model's units (CMCConfig.plan_units).
    """
    chex.assert_equal_shape([phi, phi_next])
    chex.assert_rank(r_ext, phi.ndim - 1)
    phi_next_hat, r_hat = model.apply(params, phi, a)
    sq_latent = jnp.sum(jnp.square(phi_next_hat - phi_next), axis=-1)
    if norm == "squared":
        return sq_latent + jnp.square(r_hat - r_ext)
    if norm == "norm":
        # sqrt has an infinite slope at 0; this error is only ever logged and averaged, never
        # differentiated, but keep it finite anyway.
        return jnp.sqrt(jnp.maximum(sq_latent, 1e-30)) + jnp.abs(r_hat - r_ext)
    raise ValueError(f"unknown norm {norm!r}; choose 'squared' or 'norm'")


def model_loss(
    model: LatentModel,
    params: Params,
    phi: jax.Array,
    a: jax.Array,
    phi_next: jax.Array,
    r_ext: jax.Array,
) -> jax.Array:
    """L_model (eq. 3): minibatch mean of e^prd; phi [n, latent_dim], a [n, A], r_ext [n]."""
    chex.assert_rank([phi, a, phi_next, r_ext], [2, 2, 2, 1])
    return jnp.mean(prediction_error(model, params, phi, a, phi_next, r_ext))


@struct.dataclass
class ModelState:
    """Parameters of P_hat and R_hat with their Adam state."""

    params: Params
    opt_state: optax.OptState


def _optimizer(cfg: CMCConfig) -> optax.GradientTransformation:
    return optim.adam(cfg.lr_model)


def init_state(
    model: LatentModel, cfg: CMCConfig, key: jax.Array, lr: jax.Array | None = None
) -> ModelState:
    """Fresh parameters and Adam state; `lr` this run's learning rate (default cfg.lr_model)."""
    params = model.init(key)
    opt_state = _optimizer(cfg).init(params)
    if lr is not None:
        opt_state = optim.with_learning_rate(opt_state, lr)
    return ModelState(params=params, opt_state=opt_state)


def make_model_update(model: LatentModel, cfg: CMCConfig):
    """One Adam step (learning rate cfg.lr_model) on L_model (eq. 3).

    Returns `update(state, phi, a, phi_next, r_ext) -> (state, loss)`, where loss is L_model before
    the step. phi and phi_next must come from the current encoder (see the module docstring); the
    stop_gradient here only guards against a caller differentiating through the update.
    """
    optimizer = _optimizer(cfg)

    def update(
        state: ModelState,
        phi: jax.Array,
        a: jax.Array,
        phi_next: jax.Array,
        r_ext: jax.Array,
    ) -> tuple[ModelState, jax.Array]:
        phi, a, phi_next, r_ext = jax.lax.stop_gradient((phi, a, phi_next, r_ext))
        loss, grads = jax.value_and_grad(
            lambda params: model_loss(model, params, phi, a, phi_next, r_ext)
        )(state.params)
        updates, opt_state = optimizer.update(grads, state.opt_state, state.params)
        return state.replace(
            params=optax.apply_updates(state.params, updates), opt_state=opt_state
        ), loss

    return update
