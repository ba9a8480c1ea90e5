"""Learning progress (eqs. 9-10), intrinsic reward, decay (eq. 11) and the CMC switch, every step
against a plain numpy reference."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cmc_jax.cmc import curiosity
from cmc_jax.config import CMCConfig

STEPS = 200


def _made_up_errors(seed=0, steps=STEPS):
    """A model that learns (falling error), is surprised (a bump) and learns again, plus noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(steps)
    bump = 0.8 * np.exp(-(((t - 110) / 12.0) ** 2))
    return (1.0 / (1.0 + 0.03 * t) + bump + 0.1 * rng.uniform(size=steps)).astype(np.float32)


def _numpy_reference(errors, sigma, window, lp_init, rho=1.0):
    """Eqs. 9-10 written out with 1-based t, and r_int = -LP / M with M = max(|LP|, rho M_prev),
    the running max |LP| so far for rho = 1 (0 before any LP)."""
    e = errors.astype(np.float64)
    lp, r_int, avg, avg_lag = [], [], [], []
    lp_max = 0.0
    for t in range(1, len(e) + 1):
        # <e_t> = (1/sigma) sum_{i=t-sigma+1}^{t} e_i, with e_i at e[i - 1].
        avg.append(e[max(t - sigma, 0) : t].mean())
        lag_end = t - window
        avg_lag.append(e[max(lag_end - sigma, 0) : lag_end].mean() if lag_end >= 1 else 0.0)
        if t >= sigma + window:
            lp_t = avg_lag[-1] - avg[-1]
            lp_max = max(rho * lp_max, abs(lp_t))
            r_int.append(-lp_t / lp_max if lp_max > 0 else 0.0)
        else:
            lp_t = lp_init
            r_int.append(0.0)
        lp.append(lp_t)
    return np.array(lp), np.array(r_int), np.array(avg), np.array(avg_lag)


def _run(cfg, errors):
    def step(state, e):
        state, lp, r_int = curiosity.update(state, e, cfg)
        windows = (
            curiosity.moving_average(state, cfg),
            curiosity.moving_average(state, cfg, cfg.window),
        )
        return state, (lp, r_int, *windows)

    return jax.jit(lambda es: jax.lax.scan(step, curiosity.init(cfg), es))(jnp.asarray(errors))


@pytest.mark.parametrize("sigma,window", [(5, 3), (40, 20)], ids=["small", "paper"])
def test_lp_windows_and_intrinsic_reward_match_numpy(sigma, window):
    cfg = CMCConfig(sigma=sigma, window=window, lp_init=-0.5, r_int_forget=1.0)
    errors = _made_up_errors()
    state, (lp, r_int, avg, avg_lag) = _run(cfg, errors)
    ref_lp, ref_r_int, ref_avg, ref_avg_lag = _numpy_reference(errors, sigma, window, -0.5)

    np.testing.assert_allclose(avg, ref_avg, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(avg_lag, ref_avg_lag, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(lp, ref_lp, rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(r_int, ref_r_int, rtol=1e-4, atol=1e-5)

    first = sigma + window - 1  # 0-based index of the first step with sigma + W errors
    np.testing.assert_array_equal(lp[:first], np.float32(-0.5))
    np.testing.assert_array_equal(r_int[:first], 0.0)
    # The made-up stream must exercise both signs of LP and the scaling bound.
    assert lp[first:].min() < 0 < lp[first:].max()
    assert np.all(np.abs(r_int) <= 1.0) and np.isclose(np.abs(r_int).max(), 1.0)

    assert int(state.count) == STEPS and state.lp == lp[-1]
    capacity = sigma + window
    np.testing.assert_array_equal(
        state.errors[np.arange(STEPS - capacity, STEPS) % capacity], errors[-capacity:]
    )


def test_forgetting_scale_matches_numpy_and_lets_r_int_recover():
    """rho < 1: after the early transient the scale shrinks back, so late |r_int| is larger than
    under the running max, and still within [-1, 1]."""
    cfg = CMCConfig(sigma=5, window=3, lp_init=-0.5, r_int_forget=0.95)
    errors = _made_up_errors()
    _, (lp, r_int, _, _) = _run(cfg, errors)
    ref_lp, ref_r_int, _, _ = _numpy_reference(errors, 5, 3, -0.5, rho=0.95)
    np.testing.assert_allclose(lp, ref_lp, rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(r_int, ref_r_int, rtol=1e-4, atol=1e-5)
    _, (_, r_keep, _, _) = _run(
        CMCConfig(sigma=5, window=3, lp_init=-0.5, r_int_forget=1.0), errors
    )
    assert np.all(np.abs(r_int) <= 1.0 + 1e-6)
    assert np.mean(np.abs(r_int[150:])) > 2 * np.mean(np.abs(r_keep[150:]))


@pytest.mark.parametrize("sigma,window", [(5, 3), (40, 19)], ids=["small", "authors"])
def test_window_max_error_scale_matches_numpy(sigma, window):
    """The authors' scaling: r_int = -LP_t / max_{0<=k<=W} <e_{t-k}>, exactly in [-1, 1]; the
    switch's LP itself is unchanged."""
    cfg = CMCConfig(sigma=sigma, window=window, lp_init=-0.5, r_int_scale="window_max_error")
    errors = _made_up_errors()
    _, (lp, r_int, _, _) = _run(cfg, errors)
    ref_lp, _, _, _ = _numpy_reference(errors, sigma, window, -0.5)
    e = errors.astype(np.float64)
    ref = np.zeros(STEPS)
    for t in range(sigma + window, STEPS + 1):  # 1-based t with a full window
        averages = [e[t - k - sigma : t - k].mean() for k in range(window + 1)]
        ref[t - 1] = -ref_lp[t - 1] / max(averages)
    np.testing.assert_allclose(lp, ref_lp, rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(r_int, ref, rtol=1e-4, atol=1e-6)
    assert np.all(np.abs(r_int) <= 1.0)
    # Relative progress: a stream 100x smaller gives the same r_int (a max |LP| scale would too,
    # but the running max of |LP| would not after a transient: see the forgetting test).
    _, (_, r_small, _, _) = _run(cfg, errors / 100)
    np.testing.assert_allclose(r_small, r_int, rtol=1e-3, atol=1e-5)


def test_constant_errors_give_zero_progress_and_reward():
    cfg = CMCConfig(sigma=5, window=3)
    _, (lp, r_int, _, _) = _run(cfg, np.full(20, 0.7, np.float32))
    np.testing.assert_allclose(lp[7:], 0.0, atol=1e-7)
    np.testing.assert_array_equal(r_int, 0.0)


def test_update_vmaps_over_seeds():
    cfg = CMCConfig(sigma=5, window=3, r_int_forget=1.0)
    seeds = 3
    errors = np.stack([_made_up_errors(seed, 30) for seed in range(seeds)])
    states = jax.vmap(lambda _: curiosity.init(cfg))(jnp.arange(seeds))
    update = jax.jit(jax.vmap(functools.partial(curiosity.update, cfg=cfg)))
    lps, r_ints = [], []
    for t in range(errors.shape[1]):
        states, lp, r_int = update(states, jnp.asarray(errors[:, t]))
        lps.append(lp)
        r_ints.append(r_int)
    for s in range(seeds):
        ref_lp, ref_r_int, _, _ = _numpy_reference(errors[s], 5, 3, cfg.lp_init)
        np.testing.assert_allclose(np.stack(lps)[:, s], ref_lp, rtol=1e-4, atol=1e-6)
        np.testing.assert_allclose(np.stack(r_ints)[:, s], ref_r_int, rtol=1e-4, atol=1e-5)


def test_switch_picks_the_planner_exactly_when_lp_prev_is_non_negative():
    lp_prev = jnp.array([-1.0, -1e-7, 0.0, -0.0, 1e-7, 2.0])
    planner_actions = jnp.tile(jnp.array([0.25, -0.5]), (6, 1))
    actor_actions = jnp.tile(jnp.array([-0.75, 1.0]), (6, 1))
    chosen = jax.jit(jax.vmap(curiosity.select_action))(lp_prev, planner_actions, actor_actions)
    use_planner = np.array([False, False, True, True, True, True])
    np.testing.assert_array_equal(
        chosen, np.where(use_planner[:, None], planner_actions, actor_actions)
    )
    # LP_0 = l < 0: the actor acts on the very first step (Algorithm 1 line 7).
    first = curiosity.select_action(
        curiosity.init(CMCConfig()).lp, planner_actions[0], actor_actions[0]
    )
    np.testing.assert_array_equal(first, actor_actions[0])


def test_decay_uses_the_configured_one_based_clock():
    r_ext, r_int = jnp.float32(0.5), jnp.float32(-0.8)
    episode_step, global_step = jnp.int32(3), jnp.int32(153)
    by_episode = CMCConfig(decay=0.1, decay_clock="episode_step")
    by_global = CMCConfig(decay=0.1, decay_clock="global_step")
    assert CMCConfig().decay_clock == "episode_step"

    t = curiosity.decay_time(episode_step, global_step, by_episode)
    np.testing.assert_allclose(
        curiosity.total_reward(r_ext, r_int, t, 0.1), 0.5 - 0.8 / 1.3, rtol=1e-6
    )
    t = curiosity.decay_time(episode_step, global_step, by_global)
    np.testing.assert_allclose(
        curiosity.total_reward(r_ext, r_int, t, 0.1), 0.5 - 0.8 / 16.3, rtol=1e-6
    )
    # The first step of an episode is t = 1: already annealed by 1 / (1 + D).
    t = curiosity.decay_time(jnp.int32(1), global_step, by_episode)
    np.testing.assert_allclose(curiosity.total_reward(0.0, 1.0, t, 0.1), 1.0 / 1.1, rtol=1e-6)
    np.testing.assert_allclose(
        jax.jit(curiosity.total_reward)(r_ext, r_int, jnp.int32(3), 0.0), 0.5 - 0.8, rtol=1e-6
    )
