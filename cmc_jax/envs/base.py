"""The env contract shared by every task, in the shape of MuJoCo Playground's `mjx_env`.

An Env is a set of pure functions over a `State` pytree: `reset(rng) -> State` and
`step(state, action) -> State` work under `jax.jit`, `jax.vmap` and `lax.scan`. Observations are a
dict: `"pixels/view_0"` (uint8 [H, W, 3], present when the env renders) and `"state"` (float32 [n]).
`done` is a float; truncation goes in `info["truncation"]`; reward terms in
`metrics["reward/<name>"]`. `step` returns every `metrics` and `info` key of the state it was given
(it may add more): wrappers add their own (Brax's EvalWrapper adds metrics["reward"]) and carry
the state through `lax.scan`, whose carry must keep one structure.
"""

from __future__ import annotations

import abc
import math
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
from flax import struct

from cmc_jax.config import RENDERERS, REWARDS
from cmc_jax.envs.render import Renderer
from cmc_jax.envs.warp_render import WarpRenderer

Observation = dict[str, jax.Array]

_PACKAGE = Path(__file__).resolve().parents[1]
# Where each task's MJCF is: inside the package in a wheel (pyproject.toml maps the top-level
# assets/mjcf/ there), the top-level folder itself in a checkout (and so in an editable install).
MJCF_DIRS = (_PACKAGE / "assets" / "mjcf", _PACKAGE.parent / "assets" / "mjcf")


def mjcf_path(name: str) -> Path:
    """The MJCF file `name` (e.g. "reach.xml") from the first of `MJCF_DIRS` that has it."""
    for d in MJCF_DIRS:
        if (d / name).is_file():
            return d / name
    raise FileNotFoundError(
        f"no MJCF {name!r} in {[str(d) for d in MJCF_DIRS]}: a checkout keeps it in assets/mjcf/, "
        "a wheel in cmc_jax/assets/mjcf/; reinstall from a checkout (pip install .)"
    )


@struct.dataclass
class State:
    """One world's state. `data` is the MJX `Data`; the rest follows MuJoCo Playground."""

    data: Any
    obs: Observation
    reward: jax.Array
    done: jax.Array
    metrics: dict[str, jax.Array]
    info: dict[str, Any]


class Env(abc.ABC):
    """Base class of our tasks. Subclasses call `_init_common` first in their constructor, set
    `_mj_model` and `_mjx_model` and implement reset/step and action_size; those that render call
    `_init_renderer`."""

    _mj_model: mujoco.MjModel
    _mjx_model: Any
    _reward_kind: str
    _episode_length: int
    _max_step: float
    _renderer: Renderer | WarpRenderer | None = None

    # -- many worlds: jax.vmap of reset and step, and a per-world select ------------------------
    def shared_data_leaf(self, path: jax.tree_util.KeyPath) -> bool:
        """Whether the leaf of `data` at `path` is one buffer shared by all worlds, hence not
        vmapped (MuJoCo Warp's contacts); none is here."""
        return False

    def _leaf_axes(self, state: State) -> list[int | None]:
        """vmap axis of each leaf of a State: None for the shared buffers of its data."""

        def axis(path):
            inside = path[0] == jax.tree_util.GetAttrKey("data")
            return None if inside and self.shared_data_leaf(path[1:]) else 0

        return [axis(p) for p, _ in jax.tree_util.tree_flatten_with_path(state)[0]]

    def vmap_reset(self, rngs: jax.Array) -> State:
        """reset of one world per key: jax.vmap(reset), the shared buffers left unbatched.
        (Over flat leaves: vmap's axis trees cannot hold Warp's Data classes.)"""
        like = jax.eval_shape(self.reset, rngs[0])
        leaves = jax.vmap(lambda k: jax.tree.leaves(self.reset(k)), out_axes=self._leaf_axes(like))(
            rngs
        )
        return jax.tree.unflatten(jax.tree.structure(like), leaves)

    def vmap_step(self, state: State, action: jax.Array) -> State:
        """step of every world of a `vmap_reset` state."""
        flat, tree = jax.tree.flatten(state)
        axes = self._leaf_axes(state)

        def one(leaves, a):
            return jax.tree.leaves(self.step(jax.tree.unflatten(tree, leaves), a))

        return jax.tree.unflatten(
            tree, jax.vmap(one, in_axes=(axes, 0), out_axes=axes)(flat, action)
        )

    def select_data(self, pred: jax.Array, a: Any, b: Any) -> Any:
        """a's data where pred (one world's bool, or one per world under vmap), else b's."""
        return jax.tree.map(lambda x, y: jnp.where(pred, x, y), a, b)

    def _init_common(self, reward: str, episode_length: int, max_step_deg: float) -> None:
        """Check and keep the arguments every task's constructor takes, so that a bad one fails
        the same way whichever task gets it: `reward` ("dense" | "sparse"), T = `episode_length`
        and the largest per-step joint-target change `max_step_deg` (kept in radians)."""
        if reward not in REWARDS:
            raise ValueError(f"unknown reward {reward!r}; choose one of {REWARDS}")
        if episode_length < 1:
            raise ValueError(f"episode_length must be >= 1, got {episode_length}")
        if max_step_deg <= 0:
            raise ValueError(f"max_step_deg must be > 0, got {max_step_deg}")
        self._reward_kind = reward
        self._episode_length = int(episode_length)
        self._max_step = math.radians(max_step_deg)

    def _init_renderer(
        self,
        pixels: bool,
        height: int,
        width: int,
        camera: str,
        quality: str,
        threads: int = 1,
        renderer: str = "gl",
    ) -> None:
        """Build the renderer of s_t (obs["pixels/view_0"]) from `_mj_model`, or none for
        pixels=False: `renderer` "gl" (OpenGL on the host, `threads` host threads drawing a
        batch; construction draws a test frame, so a broken EGL setup fails here) or "warp"
        (MuJoCo Warp's ray tracer on the device, envs/warp_render.py)."""
        if renderer not in RENDERERS:
            raise ValueError(f"unknown renderer {renderer!r}; choose one of {RENDERERS}")
        if renderer == "warp" and threads != 1:
            raise ValueError(f"render_threads {threads} is the 'gl' renderer's; 'warp' takes 1")
        if not pixels:
            self._renderer = None
        elif renderer == "warp":
            self._renderer = WarpRenderer(self._mj_model, height, width, camera, quality)
        else:
            self._renderer = Renderer(
                self._mj_model, height, width, camera=camera, quality=quality, threads=threads
            )

    @abc.abstractmethod
    def reset(self, rng: jax.Array) -> State: ...

    @abc.abstractmethod
    def step(self, state: State, action: jax.Array) -> State: ...

    @property
    @abc.abstractmethod
    def action_size(self) -> int: ...

    @property
    def episode_length(self) -> int:
        """T: steps after which an episode is truncated."""
        return self._episode_length

    @property
    def mj_model(self) -> mujoco.MjModel:
        return self._mj_model

    @property
    def mjx_model(self) -> Any:
        return self._mjx_model

    @property
    def renderer(self) -> Renderer | WarpRenderer | None:
        """The renderer of s_t, or None when the env gives state observations only."""
        return self._renderer

    @property
    def observation_size(self) -> dict[str, tuple[int, ...]]:
        """Shape of each observation entry, derived by tracing reset (no FLOPs spent)."""
        obs = jax.eval_shape(self.reset, jax.random.PRNGKey(0)).obs
        return {k: tuple(v.shape) for k, v in obs.items()}
