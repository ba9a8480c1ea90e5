"""Test set-up: EGL rendering and JAX's persistent compilation cache (repeat runs stay fast)."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import jax  # noqa: E402

_CACHE = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), ".cache", "jax")
jax.config.update("jax_compilation_cache_dir", _CACHE)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
