"""Save and restore the whole TrainState (params, optimiser states, replay, RNG) with orbax.

Orbax writes each checkpoint into a temporary folder and renames it when complete, so a run killed
during a save (even by SIGKILL) leaves the previous checkpoint as the latest complete one.
"""

from __future__ import annotations

import os
from typing import Any

import jax
import orbax.checkpoint as ocp


class Checkpointer:
    """A thin wrapper of `ocp.CheckpointManager` keyed by the number of episodes done."""

    def __init__(self, directory: str, keep: int = 2):
        self.directory = os.path.abspath(directory)
        self._mgr = ocp.CheckpointManager(
            self.directory,
            options=ocp.CheckpointManagerOptions(max_to_keep=keep, create=True),
        )

    def save(self, episodes_done: int, state: Any) -> None:
        self._mgr.save(episodes_done, args=ocp.args.StandardSave(state))
        # Block: the caller may donate `state` to the next jitted call right after this returns.
        self._mgr.wait_until_finished()

    def latest(self) -> int | None:
        """Episodes done at the latest complete checkpoint (None when there is none)."""
        self._mgr.reload()
        return self._mgr.latest_step()

    def restore(self, episodes_done: int, like: Any) -> Any:
        """Restore into the structure, shapes, dtypes and shardings of `like` (arrays or specs)."""
        abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, like)
        return self._mgr.restore(episodes_done, args=ocp.args.StandardRestore(abstract))

    def close(self) -> None:
        self._mgr.close()
