"""Test set-up: EGL rendering and JAX's persistent compilation cache (repeat runs stay fast)."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
# The tests' programs are tiny and mostly compile: LLVM's cheapest code generation cuts the
# suite's compile time by a quarter or more (same results: fast-math stays off). Subprocesses
# that set XLA_FLAGS keep the parent's.
FAST_COMPILE = "--xla_backend_optimization_level=0"
if FAST_COMPILE not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {FAST_COMPILE}".strip()

import jax  # noqa: E402

_CACHE = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), ".cache", "jax")
jax.config.update("jax_compilation_cache_dir", _CACHE)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)


import pytest  # noqa: E402

from cmc_jax import train  # noqa: E402


@pytest.fixture
def fresh_programs():
    """Tests that patch or count the episode function need programs traced after the patch (an
    earlier test in the same worker may have cached a Program of the same config), and must not
    leave patched programs in the cache for the tests after them."""
    train.clear_program_cache()
    yield
    train.clear_program_cache()
