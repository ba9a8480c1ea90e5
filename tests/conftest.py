"""Test set-up: EGL rendering and JAX's persistent compilation cache (repeat runs stay fast)."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
# The tests' programs are tiny and mostly compile: LLVM's cheapest code generation cuts the
# suite's compile time by a quarter or more, and XLA:CPU's older elemental emitters compile
# fusions in ~30% less time than its MLIR fusion emitters (authors reach state: 8.0/7.7 s vs
# 5.8/5.2 s, alternating, 2-core CPU, 2026-12-17). Same math either way (fast-math stays off);
# only the tests' compiles change. Subprocesses that set XLA_FLAGS keep the parent's.
for flag in ("--xla_backend_optimization_level=0", "--xla_cpu_use_fusion_emitters=false"):
    if flag.split("=")[0] not in os.environ.get("XLA_FLAGS", ""):
        os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {flag}".strip()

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
