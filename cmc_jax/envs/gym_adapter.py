"""One world of any of our envs as a `gymnasium.Env`: `gym_adapter.make("reach", pixels=False)`.

For trainers written against Gymnasium (Stable-Baselines3, CleanRL, ...). The observation is the
camera image (uint8 [H, W, 3]) when the env renders, else the "state" vector (float32 [n]); the
action is a float32 vector in [-1, 1]. `reset` and `step` are each jitted once, so the first call
of each compiles and later calls run the compiled program. `terminated` is a success (or a
topple), `truncated` the env's own time limit (`episode_length`); `info` holds the env's metrics
(success, distance, reward terms) as floats.

Seeding: `reset(seed=s)` restarts the JAX key from PRNGKey(s); each later `reset()` splits that
key, so a seeded sequence of resets is reproducible. Without any seed the first key is drawn from
Gymnasium's `np_random`.

Note that this is NOT a pure interface: the adapter holds the current state and key, as
Gymnasium's API requires. Wrapping one world per call is the slow way to use these envs; their
own `jit(vmap(...))` is the fast one.
"""

from __future__ import annotations

from typing import Any

import jax
import numpy as np

from cmc_jax import envs
from cmc_jax.envs.base import Env

try:
    import gymnasium
    from gymnasium import spaces
except ImportError as e:
    raise ImportError(
        "the Gymnasium adapter needs the ecosystem extra: pip install -e '.[ecosystem]'"
    ) from e

PIXELS = "pixels/view_0"


class GymEnv(gymnasium.Env):
    """A `gymnasium.Env` over one world of `env`, observing `obs_key` ("state" or the pixels)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, env: Env, obs_key: str | None = None, render_mode: str | None = None):
        """
        Args:
          env: one of our envs (not batched).
          obs_key: which observation to return; default the pixels if the env renders, else state.
          render_mode: None or "rgb_array" (needs an env that renders: `render` returns its image).
        """
        shapes = env.observation_size
        obs_key = obs_key or (PIXELS if PIXELS in shapes else "state")
        if obs_key not in shapes:
            raise ValueError(f"the env observes {sorted(shapes)}, not {obs_key!r}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        if render_mode == "rgb_array" and PIXELS not in shapes:
            raise ValueError("render_mode='rgb_array' needs an env that renders (pixels=True)")
        self.env, self.obs_key, self.render_mode = env, obs_key, render_mode
        if obs_key == PIXELS:
            self.observation_space = spaces.Box(0, 255, shapes[PIXELS], np.uint8)
        else:
            self.observation_space = spaces.Box(-np.inf, np.inf, shapes[obs_key], np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (env.action_size,), np.float32)
        dt = getattr(env, "dt", None)
        if dt:
            self.metadata = {**self.metadata, "render_fps": max(1, round(1.0 / dt))}
        self._reset = jax.jit(env.reset)
        self._step = jax.jit(env.step)
        self._key: jax.Array | None = None
        self._state = None

    def _observe(self) -> np.ndarray:
        # A copy: users keep what they are given, and a view of a device buffer is not theirs.
        return np.array(self._state.obs[self.obs_key], dtype=self.observation_space.dtype)

    def _info(self) -> dict[str, float]:
        return {k: float(v) for k, v in jax.device_get(self._state.metrics).items()}

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, float]]:
        super().reset(seed=seed)
        if seed is not None:
            self._key = jax.random.PRNGKey(seed)
        elif self._key is None:
            self._key = jax.random.PRNGKey(int(self.np_random.integers(2**31)))
        self._key, key = jax.random.split(self._key)
        self._state = self._reset(key)
        return self._observe(), self._info()

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, float]]:
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        # One dtype and shape, so the jitted step never traces again.
        action = np.asarray(action, np.float32).reshape(self.action_space.shape)
        self._state = self._step(self._state, action)
        done, truncation = jax.device_get(
            (self._state.done, self._state.info.get("truncation", 0.0))
        )
        truncated = bool(truncation > 0)
        terminated = bool(done > 0) and not truncated
        return self._observe(), float(self._state.reward), terminated, truncated, self._info()

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array" or self._state is None:
            return None
        return np.array(self._state.obs[PIXELS], dtype=np.uint8)


def make(name: str, render_mode: str | None = None, **overrides: Any) -> GymEnv:
    """`make("reach")` (pixels) or `make("reach", pixels=False)` (state) as a `gymnasium.Env`.

    Overrides go to `envs.make`. With render_mode="rgb_array" a state env is built with
    pixels=True behind the scenes, so `render()` has an image; it still observes the state.
    """
    if render_mode == "rgb_array" and overrides.get("pixels") is False:
        return GymEnv(
            envs.make(name, **{**overrides, "pixels": True}),
            obs_key="state",
            render_mode=render_mode,
        )
    return GymEnv(envs.make(name, **overrides), render_mode=render_mode)
