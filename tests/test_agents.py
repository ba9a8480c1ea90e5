"""DDPG and off-policy CACLA: losses against hand-computed values, gradient isolation, targets."""

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cmc_jax import config
from cmc_jax.agents import ActorBatch, make_agent
from cmc_jax.agents.cacla import cacla_actor_loss, cacla_advantage
from cmc_jax.agents.cacla import make_actor_rule as cacla_rule
from cmc_jax.agents.common import critic_loss, reconstruction_loss, soft_update, td_target
from cmc_jax.agents.ddpg import ddpg_actor_loss
from cmc_jax.replay import Transition

OBS = (16, 20, 3)  # non-square, so an H/W mix-up shows
A = 2
B = 8


@functools.lru_cache
def agent_for(algo, **overrides):
    cfg = dataclasses.replace(config.ci().agent, algo=algo, **overrides)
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


@pytest.mark.parametrize("algo", ["ddpg+cmc", "cacla+cmc"])
def test_update_metrics_equal_the_losses_of_the_paper(algo):
    agent, cfg = agent_for(algo)
    state = state_with_distinct_targets(agent)
    b = synthetic_batch()
    _, metrics = agent.update(state, b)
    p, tp = state.params, state.target_params
    phi_next_target = agent.encode(tp, b.next_obs)
    y = b.reward + cfg.gamma * b.discount * agent.q(
        tp, phi_next_target, agent.act(tp, phi_next_target)
    )
    phi = agent.encode(p, b.obs)
    mu = agent.act(p, phi)
    expected_critic = np.mean(np.square(y - agent.q(p, phi, b.action)))
    expected_rec = np.mean(np.square(agent.decode(p, phi) - b.obs / 255.0))
    if algo.startswith("ddpg"):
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
    agent, cfg = agent_for("cacla+cmc")
    assert cfg.target_update == "per_phase"
    state = state_with_distinct_targets(agent)
    new = state
    for seed in range(3):
        new, _ = agent.update(new, synthetic_batch(seed))
        new, _ = agent.update_critic(new, synthetic_batch(seed))
        new, _ = agent.update_actor(new, synthetic_batch(seed))
    assert tree_equal(new.target_params, state.target_params)
    moved = agent.update_targets(new, cfg.tau)
    _assert_targets_moved_once(cfg, state.target_params, new.params, moved.target_params)
    assert tree_equal(moved.params, new.params)


def test_critic_only_and_actor_only_steps_touch_only_their_parameters():
    agent, _ = agent_for("cacla+cmc")
    state = state_with_distinct_targets(agent)
    after_critic, m = agent.update_critic(state, synthetic_batch())
    assert set(m) == {"critic_loss", "rec_loss"}
    assert tree_equal(after_critic.params.actor, state.params.actor)
    assert tree_equal(after_critic.actor_opt_state, state.actor_opt_state)
    for part in ("encoder", "decoder", "critic"):
        assert not tree_equal(getattr(after_critic.params, part), getattr(state.params, part))
    after_actor, m = agent.update_actor(state, synthetic_batch())
    assert set(m) == {"actor_loss"}
    assert not tree_equal(after_actor.params.actor, state.params.actor)
    for part in ("encoder", "decoder", "critic"):
        assert tree_equal(getattr(after_actor.params, part), getattr(state.params, part))
    assert tree_equal(after_actor.critic_opt_state, state.critic_opt_state)


def test_cacla_td_error_advantage_over_positives_by_hand():
    """The authors' CACLA: A_hat = y - Q(s, a) (target nets' y, the stored action), the loss
    averaged over the positive samples only."""
    agent, cfg = agent_for("cacla", cacla_advantage="td_error", cacla_mean="positives")
    state = state_with_distinct_targets(agent)
    b = synthetic_batch()
    p, tp = state.params, state.target_params
    _, metrics = agent.update_actor(state, b)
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
    agent, cfg = agent_for("cacla+cmc", target_update="per_gradient_step")
    state = state_with_distinct_targets(agent)
    new, _ = agent.update(state, synthetic_batch())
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
    new, _ = agent.update(state, synthetic_batch())
    for part in ("encoder", "decoder", "critic"):
        assert tree_equal(getattr(new.params, part), getattr(state.params, part)), part
    assert not tree_equal(new.params.actor, state.params.actor)


def test_cacla_gradient_comes_only_from_positive_advantages():
    agent, cfg = agent_for("cacla+cmc")
    p = agent.init(jax.random.PRNGKey(0)).params
    b = synthetic_batch()
    rule = cacla_rule(agent.networks, cfg)
    batch = ActorBatch(
        phi_tm1=agent.encode(p, b.obs),
        a_tm1=b.action,
        r_t=b.reward,
        discount_t=b.discount,
        phi_t=agent.encode(p, b.next_obs),
    )
    phi, phi_next = batch.phi_tm1, batch.phi_t
    q_tm1 = agent.q(p, phi, agent.act(p, phi))
    q_t = agent.q(p, phi_next, agent.act(p, phi_next))
    positive = np.asarray(cacla_advantage(b.reward, b.discount, q_t, q_tm1, cfg.gamma) > 0)
    assert 0 < positive.sum() < B
    grad = functools.partial(jax.grad(rule.loss), critic_params=p.critic)
    g = grad(p.actor, b=batch)
    moved = batch.replace(a_tm1=jnp.where(positive[:, None], b.action, -b.action + 5.0))
    assert tree_equal(grad(p.actor, b=moved), g)
    only_positive = jax.tree.map(lambda x: x[positive], batch)
    g_pos = grad(p.actor, b=only_positive)
    for x, y in zip(jax.tree.leaves(g), jax.tree.leaves(g_pos), strict=True):
        np.testing.assert_allclose(x, y * positive.mean(), rtol=1e-5, atol=1e-8)
    assert any(float(jnp.abs(x).max()) > 0 for x in jax.tree.leaves(g))


def test_critic_loss_falls_on_a_fixed_batch():
    agent, _ = agent_for("ddpg+cmc")
    state = agent.init(jax.random.PRNGKey(0))
    b = synthetic_batch()
    _, first = agent.update(state, b)
    for _ in range(300):
        state, metrics = agent.update(state, b)
    assert float(metrics["critic_loss"]) < 0.05 * float(first["critic_loss"])
    assert float(metrics["rec_loss"]) < 0.8 * float(first["rec_loss"])


def test_state_mode_has_no_reconstruction_loss():
    agent = make_agent(config.ci().agent, (6,), jnp.float32, A)
    state = agent.init(jax.random.PRNGKey(0))
    assert state.params.decoder is None
    b = synthetic_batch()
    obs = jax.random.normal(jax.random.PRNGKey(5), (2, B, 6))
    new, metrics = agent.update(state, b.replace(obs=obs[0], next_obs=obs[1]))
    assert float(metrics["rec_loss"]) == 0.0
    assert np.isfinite(float(metrics["critic_loss"]))
    assert not tree_equal(new.params.encoder, state.params.encoder)


def test_update_vmaps_over_seeds():
    agent, _ = agent_for("cacla+cmc")
    states = jax.tree.map(
        lambda *x: jnp.stack(x), *(agent.init(jax.random.PRNGKey(i)) for i in range(2))
    )
    b0, b1 = synthetic_batch(0), synthetic_batch(1)
    batches = jax.tree.map(lambda x, y: jnp.stack([x, y]), b0, b1)
    new, metrics = jax.jit(jax.vmap(agent.update))(states, batches)
    assert metrics["critic_loss"].shape == (2,)
    single, single_metrics = agent.update(jax.tree.map(lambda x: x[1], states), b1)
    np.testing.assert_allclose(metrics["critic_loss"][1], single_metrics["critic_loss"], rtol=1e-5)
    for x, y in zip(jax.tree.leaves(new.params), jax.tree.leaves(single.params), strict=True):
        np.testing.assert_allclose(x[1], y, rtol=1e-4, atol=1e-6)
