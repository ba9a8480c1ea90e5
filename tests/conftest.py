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
# ... and the same cache for the processes the tests start (a CLI run, a 2-device child).
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", _CACHE)
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.5")


import pytest  # noqa: E402

from cmc_jax import train  # noqa: E402

# The tests that take 20-50 s of the 2-core CPU, heaviest first (xdist group "ci_pixels" is one
# worker's ~105 s). make test's two xdist workers take them first, so that the suite ends on
# short tests on both workers instead of one worker finishing a long one alone (idle worker
# time 80 s -> 55 s, 2026-12-17). Order only: every test still runs.
HEAVY_FIRST = (
    "tests/test_bench.py::test_stepparts",
    "tests/test_sharding.py",
    "tests/test_resume.py::test_resume_reproduces",
    "tests/test_runs.py::test_seed_axis_map",
    "tests/test_runs.py::test_seed_axis_split",
    "tests/test_runs.py::test_warp_grasp",
    "tests/test_warp_render.py",
    "tests/test_train.py::test_each_algo",
    "tests/test_sensitivity.py",
    "tests/test_runner.py::test_a_mixed_sweep",
    "tests/test_ecosystem.py::test_brax_sac",
    "tests/test_ecosystem.py::test_brax_ppo",
    "tests/test_bench.py::test_bench_train",
    "tests/test_train.py::test_planner_diagnostics",
    "tests/test_resume.py::test_sigkill",
    "tests/test_runs.py::test_runs_inside",
    "tests/test_train.py::test_per_step_phase",
    "tests/test_grasp.py::test_scripted_grasp",
    "tests/test_train.py::test_each_reading",
)


def pytest_collection_modifyitems(items):
    def rank(item):
        return next(
            (i for i, p in enumerate(HEAVY_FIRST) if item.nodeid.startswith(p)), len(HEAVY_FIRST)
        )

    items.sort(key=rank)  # stable: collection order within a rank


@pytest.fixture
def fresh_programs():
    """Tests that patch or count the episode function need programs traced after the patch (an
    earlier test in the same worker may have cached a Program of the same config), and must not
    leave patched programs in the cache for the tests after them."""
    train.clear_program_cache()
    yield
    train.clear_program_cache()
