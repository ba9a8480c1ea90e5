"""DDPG's actor (Lillicrap et al.; paper Sec. III-B, eq. 2): the deterministic policy gradient.

The critic, autoencoder and targets are shared (common.py); only the actor's loss lives here.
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


def ddpg_actor_loss(v: jax.Array) -> jax.Array:
    """-1/n sum_i Q(s_i, mu(s_i) | theta^Q): its theta^mu gradient is eq. 2's, negated."""
    chex.assert_rank(v, 1)
    return -jnp.mean(v)


def make_actor_rule(nets: Networks, cfg: AgentConfig) -> ActorRule:
    """Q is evaluated at mu(phi_s) with the current critic; only theta^mu is differentiated."""
    del cfg

    def loss(actor_params: Any, critic_params: Any, b: ActorBatch) -> jax.Array:
        mu = nets.actor.apply(actor_params, b.phi)
        return ddpg_actor_loss(nets.critic.apply(critic_params, b.phi, mu))

    return ActorRule(loss=loss, needs_next_latent=False)


def make_agent(
    cfg: AgentConfig, obs_shape: Sequence[int], obs_dtype: jnp.dtype, action_size: int
) -> Agent:
    """DDPG with the shared conv autoencoder (paper Fig. 3)."""
    return build_agent(cfg, obs_shape, obs_dtype, action_size, make_actor_rule)
