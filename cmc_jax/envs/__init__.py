"""Tasks behind one registry: `make("reach", **overrides)`, `registered()`.

Each task module registers itself when imported here. Names "playground:<EnvName>" build a MuJoCo
Playground env in our contract (`playground_adapter`), imported only when first asked for: it
pulls in Brax and Playground, which the paper's tasks never need.
"""

import os
from typing import Any

# mujoco chooses its GL backend when it is first imported, and base.py imports it.
os.environ.setdefault("MUJOCO_GL", "egl")

from cmc_jax.config import is_playground_task  # noqa: E402
from cmc_jax.envs import base  # noqa: E402
from cmc_jax.envs.base import Env, State, register, registered  # noqa: E402
from cmc_jax.envs.reach import ReachEnv  # noqa: E402

register("reach", ReachEnv)

from cmc_jax.envs import grasp  # noqa: E402, F401  (Sec. V-B; registers "grasp" itself)


def make(name: str, **overrides: Any) -> Env:
    """Build a registered env, or a "playground:<EnvName>" one, by name; keyword overrides go to
    its constructor."""
    if is_playground_task(name):
        from cmc_jax.envs import playground_adapter

        return playground_adapter.make(name, **overrides)
    return base.make(name, **overrides)


__all__ = ["Env", "ReachEnv", "State", "make", "register", "registered"]
