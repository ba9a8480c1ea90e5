"""Model-free learners (paper Sec. IV-B): DDPG or off-policy CACLA on a shared conv autoencoder.

`make_agent(cfg, obs_shape, obs_dtype, action_size)` picks the actor rule from `cfg.actor`
('ddpg' or 'cacla'; whether CMC runs beside it is CMCConfig.enabled, the trainer's business).

Adding an agent (say SAC):
  1. one file, agents/sac.py, whose `make_agent(cfg, obs_shape, obs_dtype, action_size)` returns
     an `Agent` (common.py: the contract). What the trainer takes from it and nowhere else:
     - `explore(params, phi, action, noise_std, key)`, the behaviour action around the one the
       CMC switch chose (the actor's or the planner's; noise_std in the action box's units).
       `common.gaussian_explore` is DDPG's and CACLA's; SAC would sample its policy at phi.
     - `update(state, batch, key)` (and `update_critic`, `update_actor` for the authors'
       phases), with the key for its losses' samples; its metrics, an OrderedDict, are its
       columns of metrics.csv in their order (the trainer reads them by `jax.eval_shape`).
     - for phases on one minibatch (AgentConfig.reuse_minibatch), `critic_target` and
       `actor_inputs`, what the steps read of it that does not change between them, which the
       trainer computes once and passes to the updates (their optional last argument).
  2. one registry entry here, `"sac": sac.make_agent` in `_RULES` (with its import), and the
     name among AgentConfig.actor's choices (config.py: the CLI's and the sweeps' list; a test
     checks that the two agree).
What still ties an agent to DDPG's and CACLA's shape: the trainer sets per-run learning rates
and tau (`with_run_values`) and `actor_rule` on the state, so the state must be an `AgentState`
and the name needs a `RULE_INDEX`; and `make_mixed_agent`, which one sweep over agent.actor
shares, selects between DDPG's and CACLA's losses only.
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
    """The agent of cfg.actor's actor-critic."""
    return _RULES[cfg.actor](cfg, obs_shape, obs_dtype, action_size)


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
