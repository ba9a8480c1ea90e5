"""Opt-in shims that let Brax 0.14.2's trainers run on our JAX: `install_brax_shims()`.

Brax 0.14.2 replicates its training state with `jax.device_put_replicated` (in `ppo.train`,
`sac.train`, `apg.train` and `brax.training.pmap.bcast_local_devices`). JAX deprecated that call
in 0.8.1 and removed it in 0.10.0, so those trainers stop with an AttributeError before their first
step. It is the only removed JAX API on Brax's training path (`device_put_sharded`, removed with
it, is not called there). `install_brax_shims()` puts `device_put_replicated` below back onto the
`jax` module, only where JAX lacks it; nothing is installed by importing this module.

The replacement is the one JAX's pmap migration guide gives
(https://docs.jax.dev/en/latest/migrate_pmap.html): stack copies of each leaf along a new leading
axis and place slice i on device i, with a `NamedSharding` over a one-axis mesh of those devices.
That is what Brax expects of the result: `jax.pmap` takes it without resharding, and Brax's
`_unpmap` reads `x.addressable_shards[0].data.squeeze(0)`, one slice per shard.

Remove the shim when Brax does: once an installed Brax no longer calls `jax.device_put_replicated`,
`install_brax_shims()` and this module have nothing left to do.
"""

from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

# The mesh axis the replicas are laid out along; pmap only needs one slice per device.
_AXIS = "replica"


def device_put_replicated(x: Any, devices: Sequence[jax.Device]) -> Any:
    """`x` (an array, scalar or pytree of them) stacked `len(devices)` times along a new leading
    axis, slice i on `devices[i]`: what `jax.device_put_replicated` returned, from public APIs."""
    if not isinstance(devices, Sequence) or not devices:
        raise ValueError(
            f"device_put_replicated needs a non-empty sequence of devices, got {devices!r}; "
            "pass e.g. jax.local_devices()"
        )
    sharding = NamedSharding(Mesh(np.asarray(devices), (_AXIS,)), PartitionSpec(_AXIS))

    def replicate(leaf):
        leaf = jnp.asarray(leaf)
        return jax.device_put(jnp.broadcast_to(leaf, (len(devices), *leaf.shape)), sharding)

    return jax.tree.map(replicate, x)


# What install_brax_shims() may put onto the jax module, by attribute name.
SHIMS = {"device_put_replicated": device_put_replicated}


def install_brax_shims() -> bool:
    """Set each of `SHIMS` on the `jax` module where JAX has no attribute of that name; returns
    whether anything was set. Idempotent: a second call finds them and sets nothing.

    Note that this is NOT pure: it changes the `jax` module for the whole process. Call it once,
    before Brax's `ppo.train` / `sac.train`."""
    installed = False
    for name, fn in SHIMS.items():
        if not hasattr(jax, name):
            setattr(jax, name, fn)
            installed = True
    return installed
