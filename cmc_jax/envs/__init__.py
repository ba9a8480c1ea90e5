"""Tasks built by name: `make("reach", **overrides)`.

The tasks are those of the registry `cmc_jax.tasks`; each env module is imported when its task is
first built. Names "playground:<EnvName>" build a MuJoCo Playground env in our contract
(`playground_adapter`), imported likewise: it pulls in Brax and Playground, which the paper's
tasks never need.
"""

import functools
import inspect
import os
from collections.abc import Callable
from typing import Any

# mujoco chooses its GL backend when it is first imported, and base.py imports it.
os.environ.setdefault("MUJOCO_GL", "egl")

from cmc_jax import tasks  # noqa: E402
from cmc_jax.config import PLAYGROUND_PREFIX, is_playground_task  # noqa: E402
from cmc_jax.envs.base import Env, State  # noqa: E402


def _constructor(name: str) -> Callable[..., Env]:
    """The env class of a registered task, or PlaygroundEnv with the Playground env's name bound."""
    if is_playground_task(name):
        from cmc_jax.envs import playground_adapter

        return functools.partial(playground_adapter.PlaygroundEnv, name[len(PLAYGROUND_PREFIX) :])
    return tasks.spec(name).load()


def declared(name: str) -> tuple[str, ...]:
    """The overrides task `name` declares: the keywords its constructor names (`**kwargs` names
    none, so a constructor cannot take typos silently)."""
    params = inspect.signature(_constructor(name)).parameters.values()
    return tuple(p.name for p in params if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY))


def make(name: str, **overrides: Any) -> Env:
    """Build a registered task, or a "playground:<EnvName>" one, by name; `overrides` go to its
    constructor. One it does not declare fails here with a TypeError that names the task and the
    ones it declares, not from somewhere inside the constructor."""
    takes = declared(name)
    unknown = [k for k in overrides if k not in takes]
    if unknown:
        raise TypeError(
            f"task {name!r} takes no override {', '.join(map(repr, unknown))}; it declares {takes}"
        )
    return _constructor(name)(**overrides)


__all__ = ["Env", "State", "declared", "make"]
