"""Tasks behind one registry: `make("reach", **overrides)`, `registered()`.

Each task module registers itself when imported here.
"""

import os

# mujoco chooses its GL backend when it is first imported, and base.py imports it.
os.environ.setdefault("MUJOCO_GL", "egl")

from cmc_jax.envs.base import Env, State, make, register, registered  # noqa: E402
from cmc_jax.envs.reach import ReachEnv  # noqa: E402

register("reach", ReachEnv)

from cmc_jax.envs import grasp  # noqa: E402, F401  (Sec. V-B; registers "grasp" itself)

__all__ = ["Env", "ReachEnv", "State", "make", "register", "registered"]
