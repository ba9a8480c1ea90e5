"""DDPG and off-policy CACLA: losses against hand-computed values, gradient isolation, targets."""

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cmc_jax import agents, config
from cmc_jax.agents import ActorBatch, make_agent
from cmc_jax.agents.cacla import cacla_actor_loss, cacla_advantage
from cmc_jax.agents.cacla import make_actor_rule as cacla_rule
from cmc_jax.agents.common import critic_loss, reconstruction_loss, soft_update, td_target
from cmc_jax.agents.ddpg import ddpg_actor_loss
from cmc_jax.replay import Transition

OBS = (16, 20, 3)  # non-square, so an H/W mix-up shows
A = 2
B = 8
KEY = jax.random.PRNGKey(7)  # the updates' key: DDPG and CACLA take it and draw nothing


@functools.lru_cache
def agent_for(actor, **overrides):
    cfg = dataclasses.replace(config.ci().agent, actor=actor, **overrides)
    return make_agent(cfg, OBS, jnp.uint8, A), cfg


def synthetic_batch(seed=0):
    k = jax.random.split(jax.random.PRNGKey(seed), 4)
    return Transition(
        obs=jax.random.randint(k[0], (B, *OBS), 0, 256).astype(jnp.uint8),
        action=jax.random.uniform(k[1], (B, A), minval=-1.0, maxval=1.0),
        reward=jnp.tile(jnp.array([3.0, -3.0]), B // 2),  # both signs of CACLA's A_hat
        reward_ext=jnp.zeros(B),
        discount=jnp.tile(jnp.array([1.0, 1.0, 0.0, 1.0]), B // 4),
        next_obs=jax.random.randint(k[2], (B, *OBS), 0, 256).astype(jnp.uint8),
    )


def state_with_distinct_targets(agent):
    """Targets unlike the online nets, so a loss that uses the wrong one is caught."""
    state = agent.init(jax.random.PRNGKey(0))
    return state.replace(target_params=agent.init(jax.random.PRNGKey(1)).target_params)


def tree_equal(a, b):
    return all(
        np.array_equal(x, y) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True)
    )


# Pure losses on hand-set arrays.


def test_td_target_and_critic_loss_by_hand():
    y = td_target(
        jnp.array([1.0, 0.0, -1.0]), jnp.array([1.0, 0.0, 1.0]), jnp.array([2.0, 3.0, 4.0]), 0.5
    )
    np.testing.assert_allclose(y, [2.0, 0.0, 1.0])
    np.testing.assert_allclose(critic_loss(jnp.array([1.0, 1.0, 1.0]), y), (1 + 1 + 0) / 3)


def test_reconstruction_loss_by_hand():
    target = jnp.array([[[0.0, 1.0]], [[1.0, 0.5]]])
    np.testing.assert_allclose(reconstruction_loss(jnp.full((2, 1, 2), 0.5), target), 0.75 / 4)


def test_soft_update_is_tau_weighted():
    new = soft_update({"w": jnp.array([1.0, 2.0])}, {"w": jnp.array([3.0, 6.0])}, 0.25)
    np.testing.assert_allclose(new["w"], [1.5, 3.0])


def test_ddpg_actor_loss_by_hand():
    np.testing.assert_allclose(ddpg_actor_loss(jnp.array([1.0, 2.0, 6.0])), -3.0)


def test_cacla_loss_and_mask_by_hand():
    adv = cacla_advantage(
        jnp.array([1.0, -1.0, 0.0, 0.0]),
        jnp.array([1.0, 1.0, 0.0, 1.0]),
        jnp.array([2.0, 2.0, 9.0, 0.0]),
        jnp.array([1.0, 1.0, 0.0, 0.0]),
        0.5,
    )
    np.testing.assert_allclose(adv, [1.0, -1.0, 0.0, 0.0])  # d=0 drops Q(s'); A_hat=0 is no move
    mu = jnp.array([[0.0, 0.0], [0.0, 0.0], [1.0, 1.0], [0.5, 0.5]])
    a = jnp.array([[1.0, 1.0], [2.0, 0.0], [0.0, 0.0], [0.0, 0.0]])
    np.testing.assert_allclose(cacla_actor_loss(mu, a, adv), 0.5 * 2.0 / 4)
    grad_mu = jax.grad(cacla_actor_loss)(mu, a, adv)
    np.testing.assert_array_equal(grad_mu[1:], 0.0)  # exactly zero where A_hat <= 0
    np.testing.assert_allclose(grad_mu[0], (mu[0] - a[0]) / 4)  # mean over the whole batch


# The agents' update: wiring of the shared step.


@pytest.mark.parametrize("actor", config.ACTORS)
def test_update_metrics_equal_the_losses_of_the_paper(actor):
    agent, cfg = agent_for(actor)
    state = state_with_distinct_targets(agent)
    b = synthetic_batch()
    _, metrics = agent.update(state, b, KEY)
    p, tp = state.params, state.target_params
    phi_next_target = agent.encode(tp, b.next_obs)
    y = b.reward + cfg.gamma * b.discount * agent.q(
        tp, phi_next_target, agent.act(tp, phi_next_target)
    )
    phi = agent.encode(p, b.obs)
    mu = agent.act(p, phi)
    expected_critic = np.mean(np.square(y - agent.q(p, phi, b.action)))
    expected_rec = np.mean(np.square(agent.decode(p, phi) - b.obs / 255.0))
    if actor == "ddpg":
        expected_actor = -np.mean(agent.q(p, phi, mu))
    else:
        phi_next = agent.encode(p, b.next_obs)  # the current critic, not the target (paper III-C)
        adv = b.reward + cfg.gamma * b.discount * agent.q(p, phi_next, agent.act(p, phi_next))
        adv = adv - agent.q(p, phi, mu)
        assert 0 < np.sum(adv > 0) < B
        expected_actor = np.mean((adv > 0) * 0.5 * np.sum(np.square(b.action - mu), -1))
    np.testing.assert_allclose(metrics["critic_loss"], expected_critic, rtol=1e-5)
    np.testing.assert_allclose(metrics["rec_loss"], expected_rec, rtol=1e-5)
    np.testing.assert_allclose(metrics["actor_loss"], expected_actor, rtol=1e-5, atol=1e-7)


def _assert_targets_moved_once(cfg, old_target, new_params, new_target):
    """theta'_new = tau theta_new + (1 - tau) theta'_old for omega', theta^Q', theta^mu'."""
    for part in ("encoder", "critic", "actor"):
        old_t, new_p, new_t = (getattr(x, part) for x in (old_target, new_params, new_target))
        expected = jax.tree.map(lambda t, o: cfg.tau * o + (1 - cfg.tau) * t, old_t, new_p)
        for e, got in zip(jax.tree.leaves(expected), jax.tree.leaves(new_t), strict=True):
            np.testing.assert_allclose(got, e, rtol=1e-6, atol=1e-7)


def test_per_phase_targets_stay_through_the_steps_then_move_once():
    # Algorithm 1 line 26: the targets move once after the step's training (line 25).
    agent, cfg = agent_for("cacla")
    assert cfg.target_update == "per_phase"
    state = state_with_distinct_targets(agent)
    new = state
    for seed in range(3):
        new, _ = agent.update(new, synthetic_batch(seed), KEY)
        new, _ = agent.update_critic(new, synthetic_batch(seed), KEY)
        new, _ = agent.update_actor(new, synthetic_batch(seed), KEY)
    assert tree_equal(new.target_params, state.target_params)
    moved = agent.update_targets(new, cfg.tau)
    _assert_targets_moved_once(cfg, state.target_params, new.params, moved.target_params)
    assert tree_equal(moved.params, new.params)


def test_critic_only_and_actor_only_steps_touch_only_their_parameters():
    agent, _ = agent_for("cacla")
    state = state_with_distinct_targets(agent)
    after_critic, m = agent.update_critic(state, synthetic_batch(), KEY)
    assert set(m) == {"critic_loss", "rec_loss"}
    assert tree_equal(after_critic.params.actor, state.params.actor)
    assert tree_equal(after_critic.actor_opt_state, state.actor_opt_state)
    for part in ("encoder", "decoder", "critic"):
        assert not tree_equal(getattr(after_critic.params, part), getattr(state.params, part))
    after_actor, m = agent.update_actor(state, synthetic_batch(), KEY)
    assert set(m) == {"actor_loss"}
    assert not tree_equal(after_actor.params.actor, state.params.actor)
    for part in ("encoder", "decoder", "critic"):
        assert tree_equal(getattr(after_actor.params, part), getattr(state.params, part))
    assert tree_equal(after_actor.critic_opt_state, state.critic_opt_state)


@pytest.mark.parametrize(
    ("actor", "over"),
    [("cacla", {"cacla_advantage": "td_error"}), ("cacla", {}), ("ddpg", {})],
)
def test_what_a_phase_computes_once_is_what_each_step_computes(actor, over):
    """update(_critic)'s y = critic_target and update_actor's inputs = actor_inputs (the trainer
    computes them once a phase on one minibatch) give the steps' own results; and a given y is
    the one used (a wrong one changes the critic's loss)."""
    agent, _ = agent_for(actor, **over)
    state, b = state_with_distinct_targets(agent), synthetic_batch()
    y = agent.critic_target(state, b)
    for update in (agent.update, agent.update_critic):
        assert tree_equal(update(state, b, KEY, y), update(state, b, KEY))
    wrong = update(state, b, KEY, y + 1.0)[1]["critic_loss"]
    assert abs(float(wrong) - float(update(state, b, KEY)[1]["critic_loss"])) > 0.5
    inputs = agent.actor_inputs(state, b)
    assert (inputs.y is not None) == (over.get("cacla_advantage") == "td_error")
    assert (inputs.phi_next is not None) == (actor == "cacla" and not over)
    assert tree_equal(agent.update_actor(state, b, KEY, inputs), agent.update_actor(state, b, KEY))


def test_cacla_td_error_advantage_over_positives_by_hand():
    """The authors' CACLA: A_hat = y - Q(s, a) (target nets' y, the stored action), the loss
    averaged over the positive samples only."""
    agent, cfg = agent_for("cacla", cacla_advantage="td_error", cacla_mean="positives")
    state = state_with_distinct_targets(agent)
    b = synthetic_batch()
    p, tp = state.params, state.target_params
    _, metrics = agent.update_actor(state, b, KEY)
    phi_next_t = agent.encode(tp, b.next_obs)
    y = b.reward + cfg.gamma * b.discount * agent.q(tp, phi_next_t, agent.act(tp, phi_next_t))
    phi = agent.encode(p, b.obs)
    adv = np.asarray(y - agent.q(p, phi, b.action))
    positive = adv > 0
    assert 0 < positive.sum() < B
    sq = 0.5 * np.sum(np.square(np.asarray(b.action) - np.asarray(agent.act(p, phi))), -1)
    np.testing.assert_allclose(metrics["actor_loss"], sq[positive].mean(), rtol=1e-5)
    # With no positive sample the loss (and so the step) is zero, not a division by zero.
    none = cacla_actor_loss(jnp.zeros((3, 2)), jnp.ones((3, 2)), -jnp.ones(3), "positives")
    assert float(none) == 0.0


def test_update_moves_targets_by_tau():
    agent, cfg = agent_for("cacla", target_update="per_gradient_step")
    state = state_with_distinct_targets(agent)
    new, _ = agent.update(state, synthetic_batch(), KEY)
    assert new.target_params.decoder is None
    assert int(new.steps) == 1
    for part in ("encoder", "critic", "actor"):
        assert not tree_equal(getattr(new.params, part), getattr(state.params, part))
    _assert_targets_moved_once(cfg, state.target_params, new.params, new.target_params)


def test_ddpg_actor_step_touches_only_the_actor():
    # With L_combined weighted to zero its gradient is zero and Adam's step is exactly zero, so any
    # change to omega, omega~ or theta^Q could only come from the actor's loss. CACLA's actor goes
    # through the same step in common.py.
    agent, _ = agent_for("ddpg", lambda_rec=0.0, lambda_critic=0.0)
    state = agent.init(jax.random.PRNGKey(0))
    new, _ = agent.update(state, synthetic_batch(), KEY)
    for part in ("encoder", "decoder", "critic"):
        assert tree_equal(getattr(new.params, part), getattr(state.params, part)), part
    assert not tree_equal(new.params.actor, state.params.actor)


def test_cacla_gradient_comes_only_from_positive_advantages():
    agent, cfg = agent_for("cacla")
    p = agent.init(jax.random.PRNGKey(0)).params
    b = synthetic_batch()
    rule = cacla_rule(agent.networks, cfg)
    batch = ActorBatch(
        phi=agent.encode(p, b.obs),
        action=b.action,
        reward=b.reward,
        discount=b.discount,
        phi_next=agent.encode(p, b.next_obs),
    )
    phi, phi_next = batch.phi, batch.phi_next
    v = agent.q(p, phi, agent.act(p, phi))
    v_next = agent.q(p, phi_next, agent.act(p, phi_next))
    positive = np.asarray(cacla_advantage(b.reward, b.discount, v_next, v, cfg.gamma) > 0)
    assert 0 < positive.sum() < B
    grad = functools.partial(jax.grad(rule.loss), critic_params=p.critic)
    g = grad(p.actor, b=batch)
    moved = batch.replace(action=jnp.where(positive[:, None], b.action, -b.action + 5.0))
    assert tree_equal(grad(p.actor, b=moved), g)
    only_positive = jax.tree.map(lambda x: x[positive], batch)
    g_pos = grad(p.actor, b=only_positive)
    for x, y in zip(jax.tree.leaves(g), jax.tree.leaves(g_pos), strict=True):
        np.testing.assert_allclose(x, y * positive.mean(), rtol=1e-5, atol=1e-8)
    assert any(float(jnp.abs(x).max()) > 0 for x in jax.tree.leaves(g))


def test_critic_loss_falls_on_a_fixed_batch():
    agent, _ = agent_for("ddpg")
    state = agent.init(jax.random.PRNGKey(0))
    b = synthetic_batch()
    _, first = agent.update(state, b, KEY)
    for _ in range(300):
        state, metrics = agent.update(state, b, KEY)
    assert float(metrics["critic_loss"]) < 0.05 * float(first["critic_loss"])
    assert float(metrics["rec_loss"]) < 0.8 * float(first["rec_loss"])


def test_state_mode_has_no_reconstruction_loss():
    agent = make_agent(config.ci().agent, (6,), jnp.float32, A)
    state = agent.init(jax.random.PRNGKey(0))
    assert state.params.decoder is None
    b = synthetic_batch()
    obs = jax.random.normal(jax.random.PRNGKey(5), (2, B, 6))
    new, metrics = agent.update(state, b.replace(obs=obs[0], next_obs=obs[1]), KEY)
    assert float(metrics["rec_loss"]) == 0.0
    assert np.isfinite(float(metrics["critic_loss"]))
    assert not tree_equal(new.params.encoder, state.params.encoder)


def test_update_vmaps_over_seeds():
    agent, _ = agent_for("cacla")
    states = jax.tree.map(
        lambda *x: jnp.stack(x), *(agent.init(jax.random.PRNGKey(i)) for i in range(2))
    )
    b0, b1 = synthetic_batch(0), synthetic_batch(1)
    batches = jax.tree.map(lambda x, y: jnp.stack([x, y]), b0, b1)
    new, metrics = jax.jit(jax.vmap(agent.update, (0, 0, None)))(states, batches, KEY)
    assert metrics["critic_loss"].shape == (2,)
    single, single_metrics = agent.update(jax.tree.map(lambda x: x[1], states), b1, KEY)
    np.testing.assert_allclose(metrics["critic_loss"][1], single_metrics["critic_loss"], rtol=1e-5)
    for x, y in zip(jax.tree.leaves(new.params), jax.tree.leaves(single.params), strict=True):
        np.testing.assert_allclose(x[1], y, rtol=1e-4, atol=1e-6)


def test_the_updates_draw_nothing_from_their_key():
    """DDPG and CACLA are deterministic given the minibatch: the key the trainer threads (for
    agents whose losses sample) changes nothing, so their runs' rows stay as before it."""
    for actor in config.ACTORS:
        agent, _ = agent_for(actor)
        state, b = state_with_distinct_targets(agent), synthetic_batch()
        for update in (agent.update, agent.update_critic, agent.update_actor):
            a = update(state, b, jax.random.PRNGKey(0))
            assert tree_equal(a, update(state, b, jax.random.PRNGKey(1))), (actor, update)


def test_update_metrics_keep_their_order_through_jit_and_eval_shape():
    """The trainer reads metrics.csv's columns from eval_shape of the update: the order must be
    the update's (critic, actor, reconstruction), not the sorted keys of a plain dict."""
    agent, _ = agent_for("ddpg")
    state, b = agent.init(jax.random.PRNGKey(0)), synthetic_batch()
    names = ("critic_loss", "actor_loss", "rec_loss")
    assert tuple(jax.eval_shape(agent.update, state, b, KEY)[1]) == names
    assert tuple(agent.update(state, b, KEY)[1]) == names


# Exploration (Algorithm 1 line 19).


def test_gaussian_explore_is_the_clipped_action_plus_the_keys_normal_draw():
    """a + sigma N(key), clipped: the draw the trainer made before the agent owned it."""
    agent, _ = agent_for("cacla")
    params, key = agent.init(jax.random.PRNGKey(0)).params, jax.random.PRNGKey(3)
    phi, action, std = (
        jnp.zeros(agent.networks.latent_dim),
        jnp.array([0.2, -0.95]),
        jnp.float32(0.05),
    )
    expected = jnp.clip(action + std * jax.random.normal(key, action.shape), -1.0, 1.0)
    assert np.array_equal(agent.explore(params, phi, action, std, key), expected)


def test_gaussian_explore_noise_has_the_closed_form_statistics():
    """Inside the box the noise is N(0, sigma^2) in the box's units; at a = 0.9, sigma = 0.5 the
    clip puts P(a + eps >= 1) = P(z >= 0.2) = 1 - Phi(0.2) = 0.42074 of the draws on 1."""
    agent, _ = agent_for("ddpg")
    params = agent.init(jax.random.PRNGKey(0)).params
    n = 200_000
    keys = jax.random.split(jax.random.PRNGKey(5), n)
    explore = jax.jit(jax.vmap(agent.explore, (None, None, None, None, 0)))
    phi = jnp.zeros(agent.networks.latent_dim)
    inside = explore(params, phi, jnp.zeros(A), jnp.float32(0.1), keys)  # |eps| > 1: p < 1e-20
    np.testing.assert_allclose(inside.mean(0), 0.0, atol=4 * 0.1 / np.sqrt(n))
    np.testing.assert_allclose(inside.std(0), 0.1, rtol=4 / np.sqrt(2 * n))
    near = explore(params, phi, jnp.full(A, 0.9), jnp.float32(0.5), keys)
    assert float(near.max()) == 1.0 and float(near.min()) >= -1.0
    p = 0.42074
    np.testing.assert_allclose((near == 1.0).mean(0), p, atol=4 * np.sqrt(p * (1 - p) / n))


def test_explore_with_zero_std_returns_the_action():
    agent, _ = agent_for("cacla")
    params = agent.init(jax.random.PRNGKey(0)).params
    action = jnp.array([0.3, -1.0])
    out = agent.explore(
        params,
        jnp.zeros(agent.networks.latent_dim),
        action,
        jnp.float32(0.0),
        jax.random.PRNGKey(1),
    )
    assert np.array_equal(out, action)


def test_every_actor_choice_has_an_agent():
    """AgentConfig.actor's choices and the registry are the two places a new agent is named."""
    assert set(agents._RULES) == set(config.ACTORS)
