"""MuJoCo Playground tasks behind our env contract: `envs.make("playground:CartpoleBalance")`.

`PlaygroundEnv` wraps one Playground env (pip package `playground`, module `mujoco_playground`,
in the `ecosystem` extra) so that our trainers take it like reach or grasp:

  obs      {"state": float32 [n]}: Playground's observation flattened; a dict observation gives
           its "state" entry (its other entries are kept beside it, so envs that read their own
           previous observation in `step` still see it).
  reward   Playground's own reward. Its tasks choose dense or sparse by name (CartpoleBalance,
           CartpoleBalanceSparse), so our `reward` argument is validated and otherwise unused.
  done     Playground's termination, or the time limit `episode_length` (then
           info["truncation"] = 1). Playground envs have no time limit of their own (a wrapper
           adds it), so ours is the only one. Steps are counted from data.time, which Brax-style
           auto-reset restores with the rest of `data`.
  metrics  Playground's (reward terms as "reward/<name>") plus "success" and "distance", which
           our trainer and logs read. Playground tasks have no success criterion and no target
           distance: both are always 0.

The MJX implementation defaults to "jax" (`impl`), since Warp needs a GPU; pass
`config_overrides` to change it or any other field of the task's config.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import jax
import jax.numpy as jnp
import mujoco

from cmc_jax.config import PLAYGROUND_PREFIX, ConfigError
from cmc_jax.envs.base import Env, State

try:
    import mujoco_playground
except ImportError as e:
    raise ImportError(
        "MuJoCo Playground tasks need the ecosystem extra: pip install -e '.[ecosystem]'"
    ) from e


class PlaygroundEnv(Env):
    """One MuJoCo Playground task in our contract (see the module docstring)."""

    def __init__(
        self,
        name: str,
        reward: str = "sparse",
        pixels: bool = False,
        episode_length: int = 50,
        max_step_deg: float = 20.0,
        render_quality: str = "fast",
        config_overrides: Mapping[str, Any] | None = None,
    ) -> None:
        """
        Args:
          name: a Playground env name (in `mujoco_playground.registry.ALL_ENVS`), e.g.
            "CartpoleBalance".
          reward: validated like our tasks' ("dense" | "sparse"), but the task's own reward is used.
          pixels: must be False: Playground's pixel observations come from its GPU renderer, not
            ours, so only state observations are offered.
          episode_length: T, steps before done with truncation.
          max_step_deg: checked like our tasks'; Playground actions are in the task's own units,
            so it is unused here (the trainer still scales exploration noise by it: noise_std /
            max_step_deg in action units).
          render_quality: accepted and unused (no renderer).
          config_overrides: fields of the Playground task's config, on top of {"impl": "jax"}.
        """
        self._init_common(reward, episode_length, max_step_deg)
        if pixels:
            raise ValueError(
                f"playground:{name} offers state observations only (obs='state', pixels=False): "
                "Playground renders pixels on the GPU with its own renderer, not ours"
            )
        registry = mujoco_playground.registry
        if name not in registry.ALL_ENVS:
            # A ConfigError (a ValueError) so that the CLI reports it as a bad --task.
            raise ConfigError(
                f"unknown MuJoCo Playground env {name!r}; available: {sorted(registry.ALL_ENVS)}"
            )
        overrides = dict(config_overrides or {})
        # Not every task's config has the field, and a locked ConfigDict refuses unknown keys.
        if "impl" in registry.get_default_config(name):
            overrides.setdefault("impl", "jax")
        self._env = registry.load(name, config_overrides=overrides)
        self._mj_model = self._env.mj_model
        self._name = name

        raw = jax.eval_shape(self._env.reset, jax.random.PRNGKey(0)).obs
        self._dict_obs = isinstance(raw, Mapping)
        if self._dict_obs and "state" not in raw:
            raise ValueError(
                f"playground:{name} observes {sorted(raw)} with no 'state' entry to train on"
            )
        state_spec = raw["state"] if self._dict_obs else raw
        self._state_shape, self._state_dtype = state_spec.shape, state_spec.dtype

    @property
    def name(self) -> str:
        return f"{PLAYGROUND_PREFIX}{self._name}"

    @property
    def playground_env(self) -> Any:
        """The wrapped `mujoco_playground.MjxEnv`."""
        return self._env

    @property
    def mjx_model(self) -> Any:
        return self._env.mjx_model

    @property
    def mj_model(self) -> mujoco.MjModel:
        return self._mj_model

    @property
    def action_size(self) -> int:
        return self._env.action_size

    @property
    def dt(self) -> float:
        """Seconds of simulated time per env step (the task's control timestep)."""
        return float(self._env.dt)

    # -- observation and metrics, both ways -----------------------------------------------------
    def _ours(self, raw: Any) -> dict[str, jax.Array]:
        if self._dict_obs:
            return {**raw, "state": jnp.ravel(raw["state"]).astype(jnp.float32)}
        return {"state": jnp.ravel(raw).astype(jnp.float32)}

    def _theirs(self, obs: dict[str, jax.Array]) -> Any:
        state = obs["state"].reshape(self._state_shape).astype(self._state_dtype)
        return {**obs, "state": state} if self._dict_obs else state

    def _metrics(self, previous: Mapping[str, jax.Array], pg: Mapping[str, Any]) -> dict:
        # Keys of the incoming state survive: wrappers add some and carry the state through scans.
        zero = jnp.zeros((), jnp.float32)
        return {**previous, **pg, "success": zero, "distance": zero}

    # -- the contract ---------------------------------------------------------------------------
    def reset(self, rng: jax.Array) -> State:
        s = self._env.reset(rng)
        zero = jnp.zeros((), jnp.float32)
        return State(
            data=s.data,
            obs=self._ours(s.obs),
            reward=jnp.asarray(s.reward, jnp.float32),
            done=zero,
            metrics=self._metrics({}, s.metrics),
            info={**s.info, "truncation": zero},
        )

    def step(self, state: State, action: jax.Array) -> State:
        # Copies: some Playground envs update metrics / info in place.
        theirs = mujoco_playground.State(
            state.data,
            self._theirs(state.obs),
            state.reward,
            state.done,
            dict(state.metrics),
            dict(state.info),
        )
        s = self._env.step(theirs, action)
        terminated = jnp.asarray(s.done, jnp.float32) > 0
        steps = jnp.round(s.data.time / self.dt).astype(jnp.int32)
        timeout = steps >= self._episode_length
        return State(
            data=s.data,
            obs=self._ours(s.obs),
            reward=jnp.asarray(s.reward, jnp.float32),
            done=(terminated | timeout).astype(jnp.float32),
            metrics=self._metrics(state.metrics, s.metrics),
            info={**s.info, "truncation": (timeout & ~terminated).astype(jnp.float32)},
        )
