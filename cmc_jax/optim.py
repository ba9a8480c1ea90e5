"""Adam with its learning rate in the optimiser state, so that each run of a sweep has its own.

The actor-critic (agents/common.py) and the latent model (cmc/model.py) both train with it; a
sweep sets a run's rate with `with_learning_rate` (train.RunParams).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import optax


def adam(learning_rate: float) -> optax.GradientTransformation:
    """optax.adam whose learning rate is a leaf of its state (optax.inject_hyperparams)."""
    return optax.inject_hyperparams(optax.adam)(learning_rate=learning_rate)


def with_learning_rate(opt_state: optax.OptState, learning_rate: jax.Array) -> optax.OptState:
    """The state of an `adam` with its learning rate replaced (float32, traced or not)."""
    hp = {**opt_state.hyperparams, "learning_rate": jnp.asarray(learning_rate, jnp.float32)}
    return opt_state._replace(hyperparams=hp)
