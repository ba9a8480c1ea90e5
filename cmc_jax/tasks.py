"""The task registry: the one list of our tasks, readable without importing MuJoCo.

config.py checks `EnvConfig.task` against it and reads each camera's image shape from it, and
every module imports config; so an entry names its env class by import path, and `envs.make`
imports that class when the task is first built. It lives beside config rather than in
`cmc_jax.envs`, because importing any module of that package runs its `__init__`, which imports
MuJoCo.

Adding a task:
  1. Write cmc_jax/envs/<task>.py (and its MJCF in assets/mjcf/) with a `base.Env` subclass whose
     constructor calls `self._init_common(reward, episode_length, max_step_deg)` and names every
     keyword it takes (no `**kwargs`): those are the overrides it declares, the only ones
     `envs.make` accepts and the only fields of `EnvConfig` the trainer passes it.
  2. Add one `register(TaskSpec(...))` line at the end of this module. `--task <task>` is then
     accepted, and the tests run over `names()` cover it (tests/test_tasks.py,
     tests/test_ecosystem.py).
"""

from __future__ import annotations

import dataclasses
import importlib
from collections.abc import Callable
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from cmc_jax.envs.base import Env


@dataclasses.dataclass(frozen=True)
class TaskSpec:
    name: str
    """What `--task` and `envs.make` take."""
    factory: str
    """"module:Class" of its `base.Env` subclass, imported when the task is first built."""
    image_shape: tuple[int, int]
    """(height, width) of its camera image s_t at the constructor's defaults."""

    def load(self) -> Callable[..., Env]:
        """The env class, imported now (with MuJoCo and MJX)."""
        module, _, name = self.factory.partition(":")
        return getattr(importlib.import_module(module), name)


_SPECS: dict[str, TaskSpec] = {}


def register(spec: TaskSpec) -> None:
    if spec.name in _SPECS:
        raise ValueError(f"task {spec.name!r} is registered twice")
    _SPECS[spec.name] = spec


def spec(name: str) -> TaskSpec:
    if name not in _SPECS:
        raise ValueError(f"unknown task {name!r}; registered: {names()}")
    return _SPECS[name]


def names() -> tuple[str, ...]:
    """The registered tasks, in the order they were registered (the paper's)."""
    return tuple(_SPECS)


# The paper's image sizes: 84x84 for reach, 64x32 (width 64, height 32) for grasp.
register(TaskSpec("reach", "cmc_jax.envs.reach:ReachEnv", (84, 84)))  # 3-DoF arm, Sec. V-A
register(TaskSpec("grasp", "cmc_jax.envs.grasp:GraspEnv", (32, 64)))  # NICO-like hand, Sec. V-B
