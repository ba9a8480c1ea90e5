"""checkpoint.Checkpointer: a whole pytree saved and restored exactly, old checkpoints pruned, and
an incomplete save (what SIGKILL during a write leaves) never taken for the latest.

The runner's use of it (resume to the rows of an uninterrupted run, a real SIGKILL mid-write) is
tested in test_resume.py.
"""

import os

import jax
import jax.numpy as jnp
import numpy as np

from cmc_jax.checkpoint import Checkpointer


def _tree(x):
    """Every kind of leaf a TrainState holds: float params, int counters, uint8 frames, bool
    flags and a raw PRNG key."""
    return {
        "params": {"w": jnp.arange(6.0).reshape(2, 3) * x, "b": jnp.full((3,), -x)},
        "step": jnp.int32(7 * x),
        "frames": (jnp.arange(24, dtype=jnp.uint8) * x).reshape(2, 3, 4),
        "alive": jnp.array([True, False]),
        "key": jax.random.PRNGKey(int(x)),
    }


def _assert_same(a, b):
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        assert x.dtype == y.dtype and x.shape == y.shape
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_a_saved_tree_restores_bit_for_bit_into_arrays_or_specs(tmp_path):
    ckpt = Checkpointer(str(tmp_path / "c"))
    assert ckpt.latest() is None
    ckpt.save(3, _tree(3))
    assert ckpt.latest() == 3
    # Restored into a template of other values (a fresh init) and into shape/dtype specs alike.
    _assert_same(ckpt.restore(3, _tree(1)), _tree(3))
    specs = jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype), _tree(1))
    _assert_same(ckpt.restore(3, specs), _tree(3))
    ckpt.close()


def test_only_the_newest_keep_checkpoints_stay_and_a_half_written_one_is_ignored(tmp_path):
    d = str(tmp_path / "c")
    ckpt = Checkpointer(d, keep=2)
    for episodes in (2, 4, 6):
        ckpt.save(episodes, _tree(episodes))
    assert sorted(int(n) for n in os.listdir(d) if n.isdigit()) == [4, 6]
    # Orbax writes into a temporary folder and renames it when complete: a leftover one (a
    # process killed mid-write) must not count, and the previous complete save stays latest.
    os.makedirs(os.path.join(d, "8.orbax-checkpoint-tmp-1234"))
    assert ckpt.latest() == 6
    _assert_same(ckpt.restore(ckpt.latest(), _tree(0)), _tree(6))
    ckpt.close()
    # A new Checkpointer on the folder (a resumed process) sees the same.
    again = Checkpointer(d, keep=2)
    assert again.latest() == 6
    again.close()
