"""What DDPG and off-policy CACLA share: the critic + autoencoder step, targets, the agent type.

One update (`make_update`) is one gradient step on everything:
  1. critic + encoder + decoder by L_combined = lambda_rec L_rec + lambda_critic L_critic (eq. 9),
     L_critic = 1/n sum_i (y_i - Q(s_i, a_i | omega, theta^Q))^2 (eq. 7, averaged over the batch),
     y_i = r_i + gamma d_i Q'(s_{i+1}, mu'(s_{i+1}) | omega', theta^Q') (gamma: see config),
     L_rec = mean over pixels of (g(f(s_i)) - s_i / 255)^2 (eq. 6, a mean rather than a sum);
  2. the actor theta^mu by the algorithm's rule (ddpg.py, cacla.py), on phi_s = f(s | omega)
     with gradients stopped, so the actor's loss never reaches omega, omega~ or theta^Q;
  3. the soft target update theta' <- tau theta + (1 - tau) theta' of omega', theta^Q', theta^mu'.
Both losses are evaluated at the parameters the step starts from (as Brax's SAC does), so the
actor reuses phi_s of step 1 instead of encoding s a second time.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import Any

import chex
import jax
import jax.numpy as jnp
import optax
from flax import struct

from cmc_jax.config import AgentConfig
from cmc_jax.networks import Networks, make_networks, preprocess
from cmc_jax.replay import Transition


@struct.dataclass
class Params:
    """omega (encoder f), omega~ (decoder g), theta^Q (critic head), theta^mu (actor).

    Target parameters use the same type with `decoder=None` (the decoder has no target);
    `decoder` is None in state mode too.
    """

    encoder: Any
    decoder: Any
    critic: Any
    actor: Any


@struct.dataclass
class AgentState:
    """Online params, targets (omega', theta^Q', theta^mu'), both Adam states, updates done."""

    params: Params
    target_params: Params
    critic_opt_state: optax.OptState  # over params with actor=None: omega, omega~, theta^Q
    actor_opt_state: optax.OptState  # over theta^mu
    steps: jax.Array


@struct.dataclass
class ActorBatch:
    """What an actor rule sees: phi_{t-1} = f(s_t | omega), stopped, and the stored transition.

    `phi_t` = f(s_{t+1} | omega) (online encoder, stopped) only for rules that ask for it.
    """

    phi_tm1: jax.Array
    a_tm1: jax.Array
    r_t: jax.Array
    discount_t: jax.Array
    phi_t: jax.Array | None


@dataclasses.dataclass(frozen=True)
class ActorRule:
    """An algorithm's actor update: loss(theta^mu, theta^Q, ActorBatch) -> scalar to minimise."""

    loss: Callable[[Any, Any, ActorBatch], jax.Array]
    needs_next_latent: bool


@dataclasses.dataclass(frozen=True)
class Agent:
    """Pure functions of one agent (one seed; vmap them over seeds).

    init(key) -> AgentState
    encode(params, obs [B, *obs_shape]) -> phi [B, L]
    act(params, phi [B, L]) -> mu(phi) [B, A] in [-1, 1]
    q(params, phi [B, L], a [B, A]) -> Q(phi, a) [B]
    decode(params, phi [B, L]) -> g(phi) [B, *obs_shape] (pixels only)
    update(state, batch: Transition) -> (state, {"critic_loss", "actor_loss", "rec_loss"})
    """

    networks: Networks
    init: Callable[[jax.Array], AgentState]
    encode: Callable[[Params, jax.Array], jax.Array]
    act: Callable[[Params, jax.Array], jax.Array]
    q: Callable[[Params, jax.Array, jax.Array], jax.Array]
    decode: Callable[[Params, jax.Array], jax.Array]
    update: Callable[[AgentState, Transition], tuple[AgentState, dict[str, jax.Array]]]


def td_target(
    r_t: jax.Array, discount_t: jax.Array, q_t: jax.Array, gamma: float | jax.Array
) -> jax.Array:
    """y_t = r_t + gamma d_t Q'(s_{t+1}, mu'(s_{t+1})), gradients stopped (eq. 7's target)."""
    chex.assert_equal_shape([r_t, discount_t, q_t])
    return jax.lax.stop_gradient(r_t + gamma * discount_t * q_t)


def critic_loss(q_tm1: jax.Array, y: jax.Array) -> jax.Array:
    """L_critic = 1/n sum_i (y_i - Q(s_i, a_i))^2 (eq. 7 as a minibatch mean, as DDPG)."""
    chex.assert_rank(q_tm1, 1)
    chex.assert_equal_shape([q_tm1, y])
    return jnp.mean(jnp.square(y - q_tm1))


def reconstruction_loss(recon: jax.Array, target: jax.Array) -> jax.Array:
    """L_rec = mean of (g(phi_s) - s)^2 over batch, pixels and channels, s in [0, 1] (eq. 6).

    A mean, not eq. 6's sum: it keeps lambda_rec = 0.1 meaningful at any image size.
    """
    chex.assert_equal_shape([recon, target])
    return jnp.mean(jnp.square(recon - target))


def soft_update(target: chex.ArrayTree, online: chex.ArrayTree, tau: float) -> chex.ArrayTree:
    """theta' <- tau theta + (1 - tau) theta' (DDPG's target update, tau << 1)."""
    return jax.tree.map(lambda t, o: tau * o + (1.0 - tau) * t, target, online)


def _learner(params: Params) -> Params:
    # The critic optimiser's pytree: everything L_combined trains, the actor left out.
    return params.replace(actor=None)


def _target_of(params: Params) -> Params:
    return params.replace(decoder=None)


def build_agent(
    cfg: AgentConfig,
    obs_shape: Sequence[int],
    obs_dtype: jnp.dtype,
    action_size: int,
    make_actor_rule: Callable[[Networks, AgentConfig], ActorRule],
) -> Agent:
    """The agent for one actor rule; the critic, autoencoder and targets are the same for all."""
    nets = make_networks(cfg, obs_shape, action_size)
    rule = make_actor_rule(nets, cfg)
    critic_opt = optax.adam(cfg.lr_critic)
    actor_opt = optax.adam(cfg.lr_actor)

    def encode(params: Params, obs: jax.Array) -> jax.Array:
        chex.assert_rank(obs, len(nets.obs_shape) + 1)
        return nets.encoder.apply(params.encoder, obs)

    def act(params: Params, phi: jax.Array) -> jax.Array:
        chex.assert_rank(phi, 2)
        return nets.actor.apply(params.actor, phi)

    def q(params: Params, phi: jax.Array, action: jax.Array) -> jax.Array:
        chex.assert_rank([phi, action], 2)
        return nets.critic.apply(params.critic, phi, action)

    def decode(params: Params, phi: jax.Array) -> jax.Array:
        if nets.decoder is None:
            raise ValueError("state-mode agents have no decoder g")
        chex.assert_rank(phi, 2)
        return nets.decoder.apply(params.decoder, phi)

    def init(key: jax.Array) -> AgentState:
        k_enc, k_dec, k_critic, k_actor = jax.random.split(key, 4)
        obs = jnp.zeros((1, *nets.obs_shape), obs_dtype)
        phi = jnp.zeros((1, nets.latent_dim), jnp.float32)
        action = jnp.zeros((1, action_size), jnp.float32)
        params = Params(
            encoder=nets.encoder.init(k_enc, obs),
            decoder=None if nets.decoder is None else nets.decoder.init(k_dec, phi),
            critic=nets.critic.init(k_critic, phi, action),
            actor=nets.actor.init(k_actor, phi),
        )
        return AgentState(
            params=params,
            target_params=_target_of(params),
            critic_opt_state=critic_opt.init(_learner(params)),
            actor_opt_state=actor_opt.init(params.actor),
            steps=jnp.zeros((), jnp.int32),
        )

    def combined_loss(
        learner: Params, target: Params, batch: Transition
    ) -> tuple[jax.Array, dict[str, jax.Array]]:
        """L_combined (eq. 9) and its parts; also returns phi_s for the actor step."""
        phi_tm1 = encode(learner, batch.obs)
        phi_t = encode(target, batch.next_obs)
        q_t = q(target, phi_t, act(target, phi_t))
        y = td_target(batch.reward, batch.discount, q_t, cfg.gamma)
        l_critic = critic_loss(q(learner, phi_tm1, batch.action), y)
        if nets.decoder is None:
            l_rec = jnp.zeros((), jnp.float32)
        else:
            l_rec = reconstruction_loss(decode(learner, phi_tm1), preprocess(batch.obs))
        total = cfg.lambda_rec * l_rec + cfg.lambda_critic * l_critic
        return total, {"critic_loss": l_critic, "rec_loss": l_rec, "phi_tm1": phi_tm1}

    def update(state: AgentState, batch: Transition) -> tuple[AgentState, dict[str, jax.Array]]:
        chex.assert_rank([batch.reward, batch.discount, batch.action], [1, 1, 2])
        params = state.params
        learner = _learner(params)
        (_, aux), critic_grads = jax.value_and_grad(combined_loss, has_aux=True)(
            learner, state.target_params, batch
        )

        phi_t = None
        if rule.needs_next_latent:
            phi_t = jax.lax.stop_gradient(encode(params, batch.next_obs))
        actor_batch = ActorBatch(
            phi_tm1=jax.lax.stop_gradient(aux["phi_tm1"]),
            a_tm1=batch.action,
            r_t=batch.reward,
            discount_t=batch.discount,
            phi_t=phi_t,
        )
        actor_loss, actor_grads = jax.value_and_grad(rule.loss)(
            params.actor, params.critic, actor_batch
        )

        critic_updates, critic_opt_state = critic_opt.update(
            critic_grads, state.critic_opt_state, learner
        )
        actor_updates, actor_opt_state = actor_opt.update(
            actor_grads, state.actor_opt_state, params.actor
        )
        new_params = optax.apply_updates(learner, critic_updates).replace(
            actor=optax.apply_updates(params.actor, actor_updates)
        )
        new_state = AgentState(
            params=new_params,
            target_params=soft_update(state.target_params, _target_of(new_params), cfg.tau),
            critic_opt_state=critic_opt_state,
            actor_opt_state=actor_opt_state,
            steps=state.steps + 1,
        )
        metrics = {
            "critic_loss": aux["critic_loss"],
            "actor_loss": actor_loss,
            "rec_loss": aux["rec_loss"],
        }
        return new_state, metrics

    return Agent(
        networks=nets,
        init=jax.jit(init),
        encode=encode,
        act=act,
        q=q,
        decode=decode,
        update=jax.jit(update),
    )
