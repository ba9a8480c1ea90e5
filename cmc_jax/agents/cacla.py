"""Off-policy CACLA's actor (Van Hasselt; paper Sec. III-C): move mu toward a_t where A_hat_t > 0.

The critic, autoencoder and targets are shared (common.py); only the actor's loss lives here.

A_hat_t = r_t + gamma d_t Q(s_{t+1}, mu(s_{t+1}) | theta^Q) - Q(s_t, mu(s_t) | theta^Q), with the
current (not target) encoder, critic and actor, as the paper writes it; d_t = 0 after a success
termination, like the critic's target. The per-sample rule
    if A_hat_t > 0: theta^mu <- theta^mu + alpha (a_t - mu(s_t)) grad mu(s_t)
is the gradient of 1/2 ||a_t - mu(s_t)||^2 on those samples. Over a minibatch we average over all
n samples, zeros included (not over the positive ones): each positive sample then moves the actor
by the same amount whatever the share of positives, and a batch with a single positive sample
does not take a full-size step toward one noisy action.

The `authors` preset takes their code's two choices instead (AgentConfig.cacla_advantage,
cacla_mean): A_hat_t = y - Q(s_t, a_t), the critic's TD error at the stored action with y the
critic's target (target networks), and the loss averaged over the positive samples only (their
actor is fit on those); with no positive sample the loss is 0.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import chex
import jax
import jax.numpy as jnp

from cmc_jax.agents.common import ActorBatch, ActorRule, Agent, build_agent
from cmc_jax.config import AgentConfig
from cmc_jax.networks import Networks


def cacla_advantage(
    reward: jax.Array,
    discount: jax.Array,
    v_next: jax.Array,
    v: jax.Array,
    gamma: float | jax.Array,
) -> jax.Array:
    """A_hat_t = r_t + gamma d_t Q(s_{t+1}, mu(s_{t+1})) - Q(s_t, mu(s_t)), gradients stopped."""
    chex.assert_rank([reward, discount, v_next, v], 1)
    return jax.lax.stop_gradient(reward + gamma * discount * v_next - v)


def cacla_actor_loss(
    mu: jax.Array, action: jax.Array, advantage: jax.Array, mean: str = "batch"
) -> jax.Array:
    """1/n sum_i [A_hat_i > 0] 1/2 ||a_i - mu(s_i)||^2 (mean='batch': module docstring), or the
    same sum over the number of positive samples (mean='positives'; 0 when there is none)."""
    chex.assert_rank([mu, action, advantage], [2, 2, 1])
    chex.assert_equal_shape([mu, action])
    mask = (jax.lax.stop_gradient(advantage) > 0).astype(mu.dtype)
    sq = 0.5 * jnp.sum(jnp.square(jax.lax.stop_gradient(action) - mu), axis=-1)
    if mean == "batch":
        return jnp.mean(mask * sq)
    if mean == "positives":
        return jnp.sum(mask * sq) / jnp.maximum(jnp.sum(mask), 1.0)
    raise ValueError(f"unknown cacla mean {mean!r}; choose 'batch' or 'positives'")


def make_actor_rule(nets: Networks, cfg: AgentConfig) -> ActorRule:
    """A_hat by the current critic on phi_s, phi_{s'} (online encoder), or the TD error at the
    stored action (cfg.cacla_advantage), then the masked loss."""
    td_error = cfg.cacla_advantage == "td_error"

    def loss(actor_params: Any, critic_params: Any, b: ActorBatch) -> jax.Array:
        mu = nets.actor.apply(actor_params, b.phi)
        if td_error:
            q_taken = nets.critic.apply(critic_params, b.phi, b.action)
            advantage = jax.lax.stop_gradient(b.y - q_taken)
        else:
            mu_next = nets.actor.apply(actor_params, b.phi_next)
            v = nets.critic.apply(critic_params, b.phi, mu)
            v_next = nets.critic.apply(critic_params, b.phi_next, mu_next)
            advantage = cacla_advantage(b.reward, b.discount, v_next, v, cfg.gamma)
        return cacla_actor_loss(mu, b.action, advantage, cfg.cacla_mean)

    return ActorRule(loss=loss, needs_next_latent=not td_error, needs_td_target=td_error)


def make_agent(
    cfg: AgentConfig, obs_shape: Sequence[int], obs_dtype: jnp.dtype, action_size: int
) -> Agent:
    """Off-policy CACLA with the shared conv autoencoder (paper Fig. 3)."""
    return build_agent(cfg, obs_shape, obs_dtype, action_size, make_actor_rule)
