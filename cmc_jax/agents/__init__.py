"""Model-free learners (paper Sec. IV-B): DDPG or off-policy CACLA on a shared conv autoencoder.

`make_agent(cfg, obs_shape, obs_dtype, action_size)` picks the actor rule from `cfg.actor_rule`
('ddpg' for algo 'ddpg' / 'ddpg+cmc', 'cacla' for 'cacla' / 'cacla+cmc').
"""

from __future__ import annotations

from collections.abc import Sequence

import jax.numpy as jnp

from cmc_jax.agents import cacla, ddpg
from cmc_jax.agents.common import ActorBatch, ActorRule, Agent, AgentState, Params
from cmc_jax.config import AgentConfig

__all__ = ["ActorBatch", "ActorRule", "Agent", "AgentState", "Params", "make_agent"]

_RULES = {"ddpg": ddpg.make_agent, "cacla": cacla.make_agent}


def make_agent(
    cfg: AgentConfig, obs_shape: Sequence[int], obs_dtype: jnp.dtype, action_size: int
) -> Agent:
    """The agent of cfg.algo's actor-critic (the '+cmc' part is the trainer's business)."""
    return _RULES[cfg.actor_rule](cfg, obs_shape, obs_dtype, action_size)
