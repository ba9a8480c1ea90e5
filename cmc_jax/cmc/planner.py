"""Gradient-based model-predictive planner in the learned latent space (paper Sec. IV-A, Fig. 2).

From the current encoding phi_t the planner
  1. builds the action proposal a^(0)_{t:t+H-1} by unrolling the latent model H steps with the
     actor choosing a^(0)_h = mu(phi_hat_h) at each predicted latent (phi_hat_t = phi_t);
  2. takes K gradient steps a^(i+1) = a^(i) - alpha_plan * grad L_plan(a^(i)) (eq. 5) on
     L_plan = (R* - sum_h r_hat_h)^2 (eq. 4), the r_hat_h coming from re-unrolling the model from
     phi_t with the current sequence (backprop through time);
  3. returns the first action of the optimised plan.

The paper names the executed action a^(K-1) after "K iterations"; we read that as K gradient steps
starting from the proposal, so K = 0 executes the actor's proposal unchanged.

Actions are in normalised units, the box [-1, 1] of the actor's tanh output (the env multiplies by
the maximum step). Plain gradient steps can leave the box, where the model was never trained and
the env would saturate anyway, so every iterate is clipped back to it (projected gradient
descent). The proposal is clipped too; for a tanh actor that changes nothing.

`plan` is for one example (phi_t [latent_dim]); vmap it over seeds or batches outside.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import chex
import jax
import jax.numpy as jnp
from flax import struct

from cmc_jax.cmc.model import LatentModel, Params
from cmc_jax.config import CMCConfig

Actor = Callable[[jax.Array], jax.Array]

ACTION_LOW = -1.0
ACTION_HIGH = 1.0


@struct.dataclass
class PlanInfo:
    """Diagnostics of one call of `plan`."""

    loss_init: jax.Array
    """L_plan (eq. 4) of the proposal a^(0)."""
    loss_final: jax.Array
    """L_plan of the returned plan a^(K)."""
    actions: jax.Array
    """[H, action_size]: the optimised plan a^(K)_{t:t+H-1}; its first row is the action taken."""


def _clip(actions: jax.Array) -> jax.Array:
    return jnp.clip(actions, ACTION_LOW, ACTION_HIGH)


def propose(
    model: LatentModel, params: Params, actor: Actor, phi_t: jax.Array, horizon: int
) -> jax.Array:
    """The actor's proposal a^(0)_{t:t+H-1} [H, action_size], a^(0)_h = mu(phi_hat_h) (Fig. 2)."""
    chex.assert_rank(phi_t, 1)

    def step(phi_h, _):
        a_h = _clip(actor(phi_h))
        phi_next, _ = model.apply(params, phi_h, a_h)
        return phi_next, a_h

    _, actions = jax.lax.scan(step, phi_t, None, length=horizon)
    return actions


def plan_loss(
    model: LatentModel, params: Params, phi_t: jax.Array, actions: jax.Array, r_star: float
) -> jax.Array:
    """L_plan = (R* - sum_{h=t}^{t+H-1} r_hat_h)^2 (eq. 4), with r_hat_h = R_hat(phi_hat_h, a_h)
    along the model's own unroll phi_hat_{h+1} = P_hat(phi_hat_h, a_h) from phi_hat_t = phi_t."""
    chex.assert_rank([phi_t, actions], [1, 2])

    def step(phi_h, a_h):
        phi_next, r_h = model.apply(params, phi_h, a_h)
        return phi_next, r_h

    _, r_hat = jax.lax.scan(step, phi_t, actions)
    return jnp.square(r_star - jnp.sum(r_hat))


def plan(
    model: LatentModel,
    model_params: Params,
    actor: Actor,
    phi_t: jax.Array,
    *,
    horizon: int,
    iters: int,
    lr: float | jax.Array,
    r_star: float | jax.Array,
) -> tuple[jax.Array, PlanInfo]:
    """Plan from phi_t and return (a_t [action_size], PlanInfo): the first action of the plan
    after K = `iters` steps of eq. 5 with alpha_plan = `lr` on L_plan (eq. 4) over H = `horizon`.

    `model` needs only `apply(params, phi, a) -> (phi_next_hat, r_hat)`; `actor` maps one latent
    [latent_dim] to one action [action_size]. Jittable with model, actor, horizon and iters static.
    """
    chex.assert_rank(phi_t, 1)
    if horizon < 1 or iters < 0:
        raise ValueError(f"need horizon >= 1 and iters >= 0, got H={horizon}, K={iters}")
    loss_fn = functools.partial(plan_loss, model, model_params, phi_t, r_star=r_star)

    def descend(actions, _):
        grad = jax.grad(loss_fn)(actions)
        return _clip(actions - lr * grad), None

    proposal = propose(model, model_params, actor, phi_t, horizon)
    actions, _ = jax.lax.scan(descend, proposal, None, length=iters)
    info = PlanInfo(loss_init=loss_fn(proposal), loss_final=loss_fn(actions), actions=actions)
    return actions[0], info


def make_planner(cfg: CMCConfig, model: LatentModel):
    """`plan` with H, K, alpha_plan and R* bound from cfg: `planner(model_params, actor, phi_t)`."""
    return functools.partial(
        plan,
        model,
        horizon=cfg.horizon,
        iters=cfg.plan_iters,
        lr=cfg.plan_lr,
        r_star=cfg.r_star,
    )
