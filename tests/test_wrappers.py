"""envs.wrappers: the Brax-style episode (time limit, action repeat), vmap and auto-reset
wrappers, on a counter env whose every value can be computed by hand."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import struct

from cmc_jax.envs import base, wrappers


@struct.dataclass
class _Data:
    x: jax.Array


class _CounterEnv(base.Env):
    def reset(self, rng):
        x = jax.random.randint(rng, (), 0, 3).astype(jnp.float32)
        zero = jnp.zeros(())
        return base.State(_Data(x), {"state": x[None]}, zero, zero, {}, {"truncation": zero})

    def step(self, state, action):
        x = state.data.x + action
        done = (x >= 10).astype(jnp.float32)
        return state.replace(data=_Data(x), obs={"state": x[None]}, reward=x, done=done)

    @property
    def action_size(self):
        return 1

    @property
    def episode_length(self):
        return 100


def test_episode_wrapper_limit_and_action_repeat():
    env = wrappers.EpisodeWrapper(_CounterEnv(), episode_length=3, action_repeat=2)
    state = env.reset(jax.random.PRNGKey(0))
    x0 = float(state.data.x)
    step = jax.jit(env.step)
    state = step(state, jnp.float32(1.0))
    assert state.info["steps"] == 2 and state.done == 0
    np.testing.assert_allclose(state.reward, (x0 + 1) + (x0 + 2))
    state = step(state, jnp.float32(1.0))
    assert state.info["steps"] == 4 and state.done == 1 and state.info["truncation"] == 1
    # Termination inside the repeats: the remaining repeat is skipped, no truncation.
    state = step(env.reset(jax.random.PRNGKey(0)), jnp.float32(10.0))
    assert state.data.x == x0 + 10 and state.reward == x0 + 10
    assert state.done == 1 and state.info["truncation"] == 0
    assert env.action_size == 1 and env.episode_length == 3 and env.unwrapped.episode_length == 100


def test_vmap_and_auto_reset_wrappers():
    env = wrappers.wrap(_CounterEnv(), episode_length=3, batch_size=4)
    state = env.reset(jax.random.PRNGKey(1))
    x0 = np.asarray(state.data.x)
    assert x0.shape == (4,) and state.info["first_data"].x.shape == (4,)
    assert env.observation_size == {"state": (1,)}
    step = jax.jit(env.step)
    action = jnp.array([1.0, 1.0, 1.0, 20.0])
    state = step(state, action)
    # World 3 terminated: done with its reward, but data/obs already back at the first state.
    np.testing.assert_array_equal(state.done, [0, 0, 0, 1])
    np.testing.assert_allclose(state.reward, x0 + action)
    np.testing.assert_allclose(state.data.x, np.where([0, 0, 0, 1], x0, x0 + 1))
    np.testing.assert_allclose(state.obs["state"][:, 0], state.data.x)
    state = step(step(state, action * 0 + 1), action * 0 + 1)
    # Worlds 0-2 hit the time limit at step 3; world 3 has run 2 steps of its second episode.
    np.testing.assert_array_equal(state.done, [1, 1, 1, 0])
    np.testing.assert_array_equal(state.info["truncation"], [1, 1, 1, 0])
    np.testing.assert_array_equal(state.info["steps"], [3, 3, 3, 2])
    np.testing.assert_allclose(state.data.x, np.where([1, 1, 1, 0], x0, x0 + 2))


def test_the_vmap_wrapper_refuses_an_env_whose_worlds_share_a_buffer():
    class _SharedBuffer(_CounterEnv):  # as GraspEnv(impl="warp") says of itself
        worlds = 4

    with pytest.raises(ValueError, match="impl='jax'"):
        wrappers.wrap(_SharedBuffer(), episode_length=3, batch_size=4)
    assert wrappers.wrap(_CounterEnv(), episode_length=3, batch_size=4)  # worlds None: any batch
