"""What DDPG and off-policy CACLA share: the critic + autoencoder step, targets, the agent type.

One update (`make_update`) is one gradient step on everything:
  1. critic + encoder + decoder by L_combined = lambda_rec L_rec + lambda_critic L_critic (eq. 9),
     L_critic = 1/n sum_i (y_i - Q(s_i, a_i | omega, theta^Q))^2 (eq. 7, averaged over the batch),
     y_i = r_i + gamma d_i Q'(s_{i+1}, mu'(s_{i+1}) | omega', theta^Q') (gamma: see config),
     L_rec = mean over pixels of (g(f(s_i)) - s_i / 255)^2 (eq. 6, a mean rather than a sum);
  2. the actor theta^mu by the algorithm's rule (ddpg.py, cacla.py), on phi_s = f(s | omega)
     with gradients stopped, so the actor's loss never reaches omega, omega~ or theta^Q;
  3. with target_update='per_gradient_step', the soft target update theta' <- tau theta +
     (1 - tau) theta' of omega', theta^Q', theta^mu'.
Both losses are evaluated at the parameters the step starts from (as Brax's SAC does), so the
actor reuses phi_s of step 1 instead of encoding s a second time.

The schedule's other pieces: `update_critic` (step 1 alone) and `update_actor` (step 2 alone) for
the authors' phases of critic steps, then actor steps (AgentConfig.actor_updates); and
`update_targets`, the soft update once per learning phase (target_update='per_phase', Algorithm 1
line 26), which the trainer calls after the phase's steps.
"""

from __future__ import annotations

import collections
import dataclasses
from collections.abc import Callable, Sequence
from typing import Any

import chex
import jax
import jax.numpy as jnp
import optax
from flax import struct

from cmc_jax import optim
from cmc_jax.config import AgentConfig
from cmc_jax.networks import Networks, make_networks, preprocess
from cmc_jax.replay import Transition

RULE_INDEX = {"ddpg": 0, "cacla": 1}
"""AgentState.actor_rule of each actor rule."""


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
    actor_rule: jax.Array
    """int32 []: RULE_INDEX of this run's actor rule; only an agent of both rules reads it
    (agents.make_mixed_agent: the rule is per-run data in a sweep)."""
    tau: jax.Array
    """float32 []: tau of the soft target update (per-run data; the learning rates are too, in
    the Adam states' hyperparams: `with_run_values`)."""


@struct.dataclass
class ActorBatch:
    """What an actor rule sees: phi = f(s | omega), stopped, and the stored transition
    (s, action, reward, discount, s'). One name for the latent everywhere: phi of s, phi_next of s'.

    `phi_next` = f(s' | omega) (online encoder, stopped) only for rules that ask for it, and `y`,
    the critic's target r + gamma d Q'(s', mu'(s')) (target networks, stopped), likewise.
    """

    phi: jax.Array
    action: jax.Array
    reward: jax.Array
    discount: jax.Array
    phi_next: jax.Array | None
    y: jax.Array | None = None
    rule: jax.Array | None = None


@dataclasses.dataclass(frozen=True)
class ActorRule:
    """An algorithm's actor update: loss(theta^mu, theta^Q, ActorBatch) -> scalar to minimise."""

    loss: Callable[[Any, Any, ActorBatch], jax.Array]
    needs_next_latent: bool
    needs_td_target: bool = False


@dataclasses.dataclass(frozen=True)
class Agent:
    """Pure functions of one agent (one seed; vmap them over seeds).

    init(key) -> AgentState
    encode(params, obs [B, *obs_shape]) -> phi [B, L]
    encode_act(params, obs) -> the same phi, by the acting step's encoder (its convs in
        AgentConfig.act_conv_form's form: the same function to float rounding)
    act(params, phi [B, L]) -> mu(phi) [B, A] in [-1, 1]
    explore(params, phi [L], action [A], noise_std, key) -> the behaviour action [A] in [-1, 1]
        (Algorithm 1 line 19; `gaussian_explore` by default)
    q(params, phi [B, L], a [B, A]) -> Q(phi, a) [B]
    decode(params, phi [B, L]) -> g(phi) [B, *obs_shape] (pixels only)
    update(state, batch: Transition, key[, y]) -> (state, {"critic_loss", "actor_loss",
        "rec_loss"}), on the critic's target y where given
    update_critic(state, batch, key[, y]) -> (state, {"critic_loss", "rec_loss"})
    update_actor(state, batch, key[, inputs]) -> (state, {"actor_loss"}), on `inputs` where
        given (a phase's actor-only steps on one minibatch compute them once)
    actor_inputs(state, batch[, phi, y]) -> ActorBatch, what the actor's rule reads of a minibatch
    critic_target(state, batch) -> y, the critic's target at state's target networks
    (The optional arguments let a phase of steps on one minibatch compute what does not change
    between its steps once: XLA:GPU does not hoist them out of the steps' loop, BENCHMARKS.md.)
    update_targets(state[, tau]) -> state, theta' <- tau theta + (1 - tau) theta' (tau:
        the state's own by default)

    The updates take a key for agents whose losses sample (SAC's policy); DDPG and CACLA ignore
    it. `update`'s metrics are the agent's columns of metrics.csv, in their order: the trainer
    reads their names from `jax.eval_shape` of it, so they are an OrderedDict (jit and
    eval_shape return a plain dict's keys sorted).
    """

    networks: Networks
    init: Callable[[jax.Array], AgentState]
    encode: Callable[[Params, jax.Array], jax.Array]
    encode_act: Callable[[Params, jax.Array], jax.Array]
    act: Callable[[Params, jax.Array], jax.Array]
    explore: Callable[[Params, jax.Array, jax.Array, jax.Array, jax.Array], jax.Array]
    q: Callable[[Params, jax.Array, jax.Array], jax.Array]
    decode: Callable[[Params, jax.Array], jax.Array]
    update: Callable[..., tuple[AgentState, dict[str, jax.Array]]]
    update_critic: Callable[..., tuple[AgentState, dict[str, jax.Array]]]
    update_actor: Callable[..., tuple[AgentState, dict[str, jax.Array]]]
    actor_inputs: Callable[..., ActorBatch]
    critic_target: Callable[[AgentState, Transition], jax.Array]
    update_targets: Callable[..., AgentState]


def gaussian_explore(
    params: Any, phi: jax.Array, action: jax.Array, noise_std: jax.Array, key: jax.Array
) -> jax.Array:
    """a + N(0, sigma^2), clipped to the action box [-1, 1] (Algorithm 1 line 19).

    `action` is the one the CMC switch chose, the actor's mu(phi) or the planner's, so both get
    the noise; sigma = `noise_std` is in the box's units (the trainer converts the config's
    degrees). params and phi are unused: the noise does not depend on the state.
    """
    del params, phi
    return jnp.clip(action + noise_std * jax.random.normal(key, action.shape), -1.0, 1.0)


def td_target(
    reward: jax.Array, discount: jax.Array, v_next: jax.Array, gamma: float | jax.Array
) -> jax.Array:
    """y = r + gamma d Q'(s', mu'(s')) (v_next: the target critic's value of s'), gradients
    stopped (eq. 7's target)."""
    chex.assert_equal_shape([reward, discount, v_next])
    return jax.lax.stop_gradient(reward + gamma * discount * v_next)


def critic_loss(q_taken: jax.Array, y: jax.Array) -> jax.Array:
    """L_critic = 1/n sum_i (y_i - Q(s_i, a_i))^2 (eq. 7 as a minibatch mean, as DDPG)."""
    chex.assert_rank(q_taken, 1)
    chex.assert_equal_shape([q_taken, y])
    return jnp.mean(jnp.square(y - q_taken))


def reconstruction_loss(recon: jax.Array, target: jax.Array) -> jax.Array:
    """L_rec = mean of (g(phi_s) - s)^2 over batch, pixels and channels, s in [0, 1] (eq. 6).

    A mean, not eq. 6's sum: it keeps lambda_rec = 0.1 meaningful at any image size.
    """
    chex.assert_equal_shape([recon, target])
    return jnp.mean(jnp.square(recon - target))


def soft_update(target: chex.ArrayTree, online: chex.ArrayTree, tau: float) -> chex.ArrayTree:
    """theta' <- tau theta + (1 - tau) theta' (DDPG's target update, tau << 1)."""
    return jax.tree.map(lambda t, o: tau * o + (1.0 - tau) * t, target, online)


def with_run_values(
    state: AgentState, lr_critic: jax.Array, lr_actor: jax.Array, tau: jax.Array
) -> AgentState:
    """The state with this run's learning rates (in the Adam states) and tau: per-run values of a
    sweep (train.RunParams)."""

    return state.replace(
        critic_opt_state=optim.with_learning_rate(state.critic_opt_state, lr_critic),
        actor_opt_state=optim.with_learning_rate(state.actor_opt_state, lr_actor),
        tau=jnp.asarray(tau, jnp.float32),
    )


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
    critic_opt = optim.adam(cfg.lr_critic)
    actor_opt = optim.adam(cfg.lr_actor)

    def encode(params: Params, obs: jax.Array) -> jax.Array:
        chex.assert_rank(obs, len(nets.obs_shape) + 1)
        return nets.encoder.apply(params.encoder, obs)

    def encode_act(params: Params, obs: jax.Array) -> jax.Array:
        chex.assert_rank(obs, len(nets.obs_shape) + 1)
        return (nets.act_encoder or nets.encoder).apply(params.encoder, obs)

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
            actor_rule=jnp.asarray(RULE_INDEX[cfg.actor], jnp.int32),
            tau=jnp.asarray(cfg.tau, jnp.float32),
        )

    def td_target_of(target: Params, batch: Transition) -> jax.Array:
        phi_next = encode(target, batch.next_obs)
        return td_target(
            batch.reward, batch.discount, q(target, phi_next, act(target, phi_next)), cfg.gamma
        )

    def combined_loss(
        learner: Params, target: Params, batch: Transition, y: jax.Array | None = None
    ) -> tuple[jax.Array, dict[str, jax.Array]]:
        """L_combined (eq. 9) and its parts; also returns phi_s and y for the actor step. `y`,
        the critic's target, is computed from `target` unless given."""
        phi = encode(learner, batch.obs)
        if y is None:
            y = td_target_of(target, batch)
        l_critic = critic_loss(q(learner, phi, batch.action), y)
        if nets.decoder is None:
            l_rec = jnp.zeros((), jnp.float32)
        else:
            l_rec = reconstruction_loss(decode(learner, phi), preprocess(batch.obs))
        total = cfg.lambda_rec * l_rec + cfg.lambda_critic * l_critic
        return total, {"critic_loss": l_critic, "rec_loss": l_rec, "phi": phi, "y": y}

    def critic_grads(state: AgentState, batch: Transition, y: jax.Array | None = None):
        chex.assert_rank([batch.reward, batch.discount, batch.action], [1, 1, 2])
        (_, aux), grads = jax.value_and_grad(combined_loss, has_aux=True)(
            _learner(state.params), state.target_params, batch, y
        )
        return grads, aux

    def critic_target(state: AgentState, batch: Transition) -> jax.Array:
        """y = r + gamma d Q'(s', mu'(s')) at state's target networks (the same at every step of
        a phase on one minibatch whose targets move after it, so the trainer computes it once)."""
        return td_target_of(state.target_params, batch)

    def actor_inputs(
        state: AgentState, batch: Transition, phi: jax.Array | None = None, y=None
    ) -> ActorBatch:
        """What the actor's rule reads of `batch` at state's params (phi_s and y reused when
        given), all stopped. The same at every actor-only step of a phase on one minibatch (the
        steps move theta^mu only), so the trainer computes it once there (`update_actor`'s
        `inputs`)."""
        params = state.params
        if phi is None:
            phi = encode(params, batch.obs)
        if rule.needs_td_target and y is None:
            y = td_target_of(state.target_params, batch)
        phi_next = None
        if rule.needs_next_latent:
            phi_next = jax.lax.stop_gradient(encode(params, batch.next_obs))
        return ActorBatch(
            phi=jax.lax.stop_gradient(phi),
            action=batch.action,
            reward=batch.reward,
            discount=batch.discount,
            phi_next=phi_next,
            y=None if y is None else jax.lax.stop_gradient(y),
            rule=state.actor_rule,
        )

    def actor_grads(state: AgentState, inputs: ActorBatch):
        """theta^mu's loss and gradient at state.params."""
        params = state.params
        return jax.value_and_grad(rule.loss)(params.actor, params.critic, inputs)

    def apply_critic(state: AgentState, grads) -> AgentState:
        learner = _learner(state.params)
        updates, opt_state = critic_opt.update(grads, state.critic_opt_state, learner)
        new = optax.apply_updates(learner, updates).replace(actor=state.params.actor)
        return state.replace(params=new, critic_opt_state=opt_state)

    def apply_actor(state: AgentState, grads) -> AgentState:
        updates, opt_state = actor_opt.update(grads, state.actor_opt_state, state.params.actor)
        new = state.params.replace(actor=optax.apply_updates(state.params.actor, updates))
        return state.replace(params=new, actor_opt_state=opt_state)

    def update_targets(state: AgentState, tau: float | jax.Array | None = None) -> AgentState:
        tau = state.tau if tau is None else tau
        return state.replace(
            target_params=soft_update(state.target_params, _target_of(state.params), tau)
        )

    def finish(state: AgentState) -> AgentState:
        state = state.replace(steps=state.steps + 1)
        if cfg.target_update == "per_gradient_step":
            state = update_targets(state)
        return state

    # The updates' keys are unused: these losses are deterministic given the minibatch.
    def update(
        state: AgentState, batch: Transition, key: jax.Array, y: jax.Array | None = None
    ) -> tuple[AgentState, dict[str, jax.Array]]:
        """One step of L_combined and the actor's rule, both at the step's starting params (on
        the critic's target `y` where the caller has it: critic_target(state, batch))."""
        del key
        c_grads, aux = critic_grads(state, batch, y)
        actor_loss, a_grads = actor_grads(state, actor_inputs(state, batch, aux["phi"], aux["y"]))
        new_state = finish(apply_actor(apply_critic(state, c_grads), a_grads))
        metrics = collections.OrderedDict(
            critic_loss=aux["critic_loss"], actor_loss=actor_loss, rec_loss=aux["rec_loss"]
        )
        return new_state, metrics

    def update_critic(
        state: AgentState, batch: Transition, key: jax.Array, y: jax.Array | None = None
    ):
        """One step of L_combined alone (critic and autoencoder), on `y` where given."""
        del key
        c_grads, aux = critic_grads(state, batch, y)
        new_state = finish(apply_critic(state, c_grads))
        return new_state, {"critic_loss": aux["critic_loss"], "rec_loss": aux["rec_loss"]}

    def update_actor(
        state: AgentState, batch: Transition, key: jax.Array, inputs: ActorBatch | None = None
    ):
        """One step of the actor's rule alone (phi_s from the current encoder, stopped), on
        `inputs` = actor_inputs(state, batch) where the caller has them."""
        del key
        if inputs is None:
            inputs = actor_inputs(state, batch)
        actor_loss, a_grads = actor_grads(state, inputs)
        return apply_actor(state, a_grads), {"actor_loss": actor_loss}

    return Agent(
        networks=nets,
        init=jax.jit(init),
        encode=encode,
        encode_act=encode_act,
        act=act,
        explore=gaussian_explore,
        q=q,
        decode=decode,
        update=jax.jit(update),
        update_critic=jax.jit(update_critic),
        update_actor=jax.jit(update_actor),
        actor_inputs=jax.jit(actor_inputs),
        critic_target=jax.jit(critic_target),
        update_targets=jax.jit(update_targets),
    )
