"""Model-free learners (paper Sec. IV-B): DDPG or off-policy CACLA on a shared conv autoencoder.

`make_agent(cfg, obs_shape, obs_dtype, action_size)` picks the actor rule from `cfg.actor_rule`
('ddpg' for algo 'ddpg' / 'ddpg+cmc', 'cacla' for 'cacla' / 'cacla+cmc').
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import jax.numpy as jnp

from cmc_jax.agents import cacla, ddpg
from cmc_jax.agents.common import (
    RULE_INDEX,
    ActorBatch,
    ActorRule,
    Agent,
    AgentState,
    Params,
    build_agent,
    with_run_values,
)
from cmc_jax.config import AgentConfig
from cmc_jax.networks import Networks

__all__ = [
    "RULE_INDEX",
    "ActorBatch",
    "ActorRule",
    "Agent",
    "AgentState",
    "Params",
    "make_agent",
    "make_mixed_agent",
    "with_run_values",
]

_RULES = {"ddpg": ddpg.make_agent, "cacla": cacla.make_agent}


def make_agent(
    cfg: AgentConfig, obs_shape: Sequence[int], obs_dtype: jnp.dtype, action_size: int
) -> Agent:
    """The agent of cfg.algo's actor-critic (the '+cmc' part is the trainer's business)."""
    return _RULES[cfg.actor_rule](cfg, obs_shape, obs_dtype, action_size)


def _mixed_rule(nets: Networks, cfg: AgentConfig) -> ActorRule:
    """Both actor losses, the run's chosen by AgentState.actor_rule (a select: the other rule's
    loss is computed and gets no gradient)."""
    rules = {"ddpg": ddpg.make_actor_rule(nets, cfg), "cacla": cacla.make_actor_rule(nets, cfg)}

    def loss(actor_params, critic_params, b: ActorBatch) -> jax.Array:
        values = {k: r.loss(actor_params, critic_params, b) for k, r in rules.items()}
        return jnp.where(b.rule == RULE_INDEX["ddpg"], values["ddpg"], values["cacla"])

    return ActorRule(
        loss=loss,
        needs_next_latent=any(r.needs_next_latent for r in rules.values()),
        needs_td_target=any(r.needs_td_target for r in rules.values()),
    )


def make_mixed_agent(
    cfg: AgentConfig, obs_shape: Sequence[int], obs_dtype: jnp.dtype, action_size: int
) -> Agent:
    """An agent whose actor rule is per-run data (AgentState.actor_rule): DDPG and CACLA runs of
    one sweep share its program. A run's rule is cfg's unless the state says otherwise."""
    return build_agent(cfg, obs_shape, obs_dtype, action_size, _mixed_rule)
