"""cmc_jax: the Curious Meta-Controller in JAX/Flax on MuJoCo MJX."""

__version__ = "0.1.0"
