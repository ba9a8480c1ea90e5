"""Brax-style wrappers, so that Brax's trainers (and ours) can take any Env.

The usual stack is `wrap(env, episode_length)`: EpisodeWrapper -> VmapWrapper -> AutoResetWrapper,
the order of Brax's `wrap_for_brax_training`.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

from cmc_jax.envs.base import Env, State


def _where_done(done: jax.Array, x: jax.Array, y: jax.Array) -> jax.Array:
    """x where done else y, with done [B...] broadcast over the trailing dims of x [B..., ...]."""
    done = jnp.reshape(done, done.shape + (1,) * (x.ndim - done.ndim))
    return jnp.where(done > 0, x, y)


class Wrapper(Env):
    """Passes everything through to the wrapped env; attribute lookups fall through too."""

    def __init__(self, env: Env) -> None:
        self.env = env

    def reset(self, rng: jax.Array) -> State:
        return self.env.reset(rng)

    def step(self, state: State, action: jax.Array) -> State:
        return self.env.step(state, action)

    @property
    def action_size(self) -> int:
        return self.env.action_size

    @property
    def episode_length(self) -> int:
        return self.env.episode_length

    @property
    def mj_model(self) -> Any:
        return self.env.mj_model

    @property
    def mjx_model(self) -> Any:
        return self.env.mjx_model

    @property
    def observation_size(self) -> dict[str, tuple[int, ...]]:
        """Per-world shapes, whatever the wrappers do to the batch."""
        return self.env.observation_size

    @property
    def unwrapped(self) -> Env:
        return self.env.unwrapped if isinstance(self.env, Wrapper) else self.env

    def __getattr__(self, name: str) -> Any:
        # Only reached for names this class lacks; "env" itself must not recurse before __init__.
        if name == "env":
            raise AttributeError(name)
        return getattr(self.env, name)


class EpisodeWrapper(Wrapper):
    """Counts steps in info["steps"], ends episodes after `episode_length` steps, repeats actions.

    Each step applies the action `action_repeat` times and sums the rewards; once the env reports
    done inside the repeats, the remaining repeats are skipped. On the time limit done = 1 and
    info["truncation"] = 1 unless the env terminated by itself; a truncation the env reports (its
    own time limit) is kept, so it is never mistaken for a termination.
    """

    def __init__(self, env: Env, episode_length: int, action_repeat: int = 1) -> None:
        if episode_length < 1 or action_repeat < 1:
            raise ValueError("episode_length and action_repeat must be >= 1")
        super().__init__(env)
        self._limit = int(episode_length)
        self.action_repeat = int(action_repeat)

    @property
    def episode_length(self) -> int:
        return self._limit

    def reset(self, rng: jax.Array) -> State:
        state = self.env.reset(rng)
        zero = jnp.zeros_like(state.done)
        info = {**state.info, "steps": jnp.zeros(zero.shape, jnp.int32), "truncation": zero}
        return state.replace(info=info)

    def step(self, state: State, action: jax.Array) -> State:
        def repeat(carry, _):
            s, total, ended = carry
            nxt = self.env.step(s, action)
            # A world that is already done keeps its state and earns nothing more.
            s = jax.tree.map(lambda a, b: _where_done(ended, a, b), s, nxt)
            total = total + jnp.where(ended > 0, 0.0, nxt.reward)
            return (s, total, jnp.maximum(ended, nxt.done)), None

        ended0 = jnp.zeros_like(state.done)
        start = state.replace(done=ended0)
        (state, reward, _), _ = jax.lax.scan(
            repeat, (start, jnp.zeros_like(state.reward), ended0), None, length=self.action_repeat
        )
        steps = state.info["steps"] + self.action_repeat
        env_trunc = state.info.get("truncation", jnp.zeros_like(state.done))
        terminated = state.done * (1.0 - env_trunc)
        at_limit = steps >= self._limit
        done = jnp.where(at_limit, 1.0, state.done).astype(state.done.dtype)
        truncation = jnp.where(at_limit, 1.0 - terminated, env_trunc).astype(state.done.dtype)
        info = {**state.info, "steps": steps, "truncation": truncation}
        return state.replace(reward=reward, done=done, info=info)


class VmapWrapper(Wrapper):
    """A batch of worlds: reset maps over keys, step over (state, action).

    With `batch_size`, reset takes one key and splits it; without, it takes a batch of keys.
    """

    def __init__(self, env: Env, batch_size: int | None = None) -> None:
        super().__init__(env)
        if getattr(env.unwrapped, "worlds", None) is not None:
            raise ValueError(
                f"{type(env.unwrapped).__name__} steps on MuJoCo Warp, which keeps all worlds' "
                "contacts in one buffer that is not batched; this wrapper (and Brax's trainers) "
                "vmap every leaf of the state, which that buffer does not allow. Build the env "
                "with impl='jax' here; cmc_jax's own runner batches Warp worlds (Env.vmap_step)."
            )
        self.batch_size = batch_size

    def reset(self, rng: jax.Array) -> State:
        if self.batch_size is not None:
            rng = jax.random.split(rng, self.batch_size)
        return jax.vmap(self.env.reset)(rng)

    def step(self, state: State, action: jax.Array) -> State:
        return jax.vmap(self.env.step)(state, action)


class AutoResetWrapper(Wrapper):
    """On done, the next episode starts from the stored first state (Brax's semantics).

    reset keeps the first `data` and `obs` in info["first_data"] / info["first_obs"]. A step that
    ends an episode returns done = 1 with that step's reward, metrics and info (truncation), but the
    first state's data and obs, so the policy acts on them next; the step after that resets
    info["steps"]. Every episode of a world restarts from the same first state: draw a new one
    (a new target) by calling reset.
    """

    def reset(self, rng: jax.Array) -> State:
        state = self.env.reset(rng)
        return state.replace(info={**state.info, "first_data": state.data, "first_obs": state.obs})

    def step(self, state: State, action: jax.Array) -> State:
        info = dict(state.info)
        if "steps" in info:
            info["steps"] = jnp.where(state.done > 0, 0, info["steps"]).astype(info["steps"].dtype)
        state = state.replace(done=jnp.zeros_like(state.done), info=info)
        state = self.env.step(state, action)

        def reset_where_done(first, current):
            return jax.tree.map(lambda a, b: _where_done(state.done, a, b), first, current)

        return state.replace(
            data=reset_where_done(state.info["first_data"], state.data),
            obs=reset_where_done(state.info["first_obs"], state.obs),
        )


def wrap(
    env: Env, episode_length: int, action_repeat: int = 1, batch_size: int | None = None
) -> Env:
    """Episode limit, batch of worlds and auto-reset, stacked as Brax's trainers expect."""
    env = EpisodeWrapper(env, episode_length, action_repeat)
    env = VmapWrapper(env, batch_size)
    return AutoResetWrapper(env)
