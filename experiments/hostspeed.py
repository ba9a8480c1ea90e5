"""How fast this machine's host CPU runs MuJoCo, and what might slow it (issue 21).

impl 'mujoco' steps grasp in MuJoCo's C library on the host, so its acting step costs whatever
the host CPU takes. On 2026-12-25 the H100 machines' hosts took 3.2-3.5x longer than the 2-core
CI CPU for the same worlds (bench_host_parts: 20 worlds on 1 thread 7.12 ms there, 2.24 here).
This probe says why as far as a process can see: the CPU's model and clock, the cgroup's CPU
quota, the hypervisor's steal time, and single-thread yardsticks (a Python loop, the small
numpy ops of a host step, MuJoCo's mj_step of grasp's model) and rollout's scaling over
threads, first before jax has started a backend, then (with --jax) after it has started one
and run a program on it, so that a slowdown from the accelerator's runtime shows as the second
set against the first.

    python -m experiments.hostspeed --out runs/hostspeed.json [--jax]
"""

from __future__ import annotations

import argparse
import inspect
import json
import os
import platform
import re
import threading
import time
from pathlib import Path

import mujoco
import numpy as np
from mujoco import rollout

from cmc_jax.envs import grasp


def _read(path: str) -> str | None:
    try:
        return Path(path).read_text()
    except OSError:
        return None


def cpu_quota(cpu_max: str | None, quota: str | None = None, period: str | None = None):
    """CPUs the cgroup allows (None: no limit or unknown), from cgroup v2's cpu.max ("max 100000"
    or "400000 100000") or v1's cfs_quota_us / cfs_period_us."""
    if cpu_max is not None:
        q, p = cpu_max.split()[:2]
        return None if q == "max" else int(q) / int(p)
    if quota is not None and period is not None and int(quota) > 0:
        return int(quota) / int(period)
    return None


def _stat() -> tuple[int, int]:
    """(all jiffies, steal jiffies) from /proc/stat's cpu line; (0, 0) where it is absent."""
    text = _read("/proc/stat")
    if not text:
        return 0, 0
    fields = [int(x) for x in text.splitlines()[0].split()[1:]]
    return sum(fields[:8]), fields[7] if len(fields) > 7 else 0


def cpu_facts() -> dict:
    info = _read("/proc/cpuinfo") or ""
    models = sorted(set(re.findall(r"^model name\s*:\s*(.+)$", info, re.M)))
    mhz = [float(x) for x in re.findall(r"^cpu MHz\s*:\s*([\d.]+)$", info, re.M)]
    flags = re.search(r"^flags\s*:\s*(.+)$", info, re.M)
    return {
        "cpu_model": models,
        "cpu_mhz_min_max": [min(mhz), max(mhz)] if mhz else None,
        "avx512": bool(flags and "avx512f" in flags.group(1).split()),
        "cpu_count": os.cpu_count(),
        "affinity": len(os.sched_getaffinity(0)),
        "cgroup_cpus": cpu_quota(
            _read("/sys/fs/cgroup/cpu.max"),
            _read("/sys/fs/cgroup/cpu/cpu.cfs_quota_us"),
            _read("/sys/fs/cgroup/cpu/cpu.cfs_period_us"),
        ),
        "loadavg": (_read("/proc/loadavg") or "").split()[:3],
        "cpu_pressure": (_read("/proc/pressure/cpu") or "").strip() or None,
        "python": platform.python_version(),
        "mujoco": mujoco.__version__,
        "numpy": np.__version__,
    }


def best_of(fn, reps: int = 5) -> float:
    """Best of `reps` calls of fn, seconds."""
    best = float("inf")
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def grasp_model() -> mujoco.MjModel:
    """grasp's MjModel with GraspEnv's default solver settings, without building the env (whose
    MJX model would start jax's backend)."""
    defaults = inspect.signature(grasp.GraspEnv).parameters
    m = mujoco.MjModel.from_xml_path(str(grasp.XML_PATH))
    m.opt.iterations = defaults["solver_iterations"].default
    m.opt.ls_iterations = defaults["ls_iterations"].default
    return m


def yardsticks(m: mujoco.MjModel, steps: int = 500, threads=(1, 2, 4, 8, 16)) -> dict:
    """Single-thread yardsticks (us) and rollout's world-steps a ms over `threads` threads."""

    def loop():
        s = 0
        for i in range(100_000):
            s += i

    x = np.random.default_rng(0).normal(size=(20, 30))

    def small():  # the kind of numpy a host step does between its rollout calls
        for _ in range(100):
            y = np.concatenate([x[:, :1], x[:, 1:10], x[:, 10:]], axis=1)
            np.where(np.isfinite(y).all(axis=1)[:, None], y, 0.0).astype(np.float32)

    d = mujoco.MjData(m)
    held = np.array([0.3] + [np.radians(grasp.FINGER_OPEN_DEG)] * (m.nu - 1))  # an open reach

    def step():
        mujoco.mj_resetData(m, d)
        d.ctrl[:] = held
        for _ in range(steps):
            mujoco.mj_step(m, d)

    out = {
        "python_loop_1e5_us": 1e6 * best_of(loop),
        "numpy_small_ops_us": 1e6 * best_of(small) / 100,
        "mj_step_us": 1e6 * best_of(step) / steps,
    }
    worlds, nstep = 32, 100
    d0 = mujoco.MjData(m)
    size = mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    state = np.empty((worlds, size))
    for i in range(worlds):
        mujoco.mj_resetData(m, d0)
        mujoco.mj_getState(m, d0, state[i], mujoco.mjtState.mjSTATE_FULLPHYSICS)
    ctrl = np.broadcast_to(held, (worlds, nstep, m.nu)).copy()
    ctrl[:, :, 0] = np.linspace(-0.5, 0.5, worlds)[:, None]  # each world its own reach
    rate = {}
    for n in threads:
        if n > (os.cpu_count() or 1):
            continue
        datas = [mujoco.MjData(m) for _ in range(n)]
        with rollout.Rollout(nthread=n if n > 1 else 0) as pool:

            def run(pool=pool, datas=datas):
                pool.rollout([m] * worlds, datas, state, ctrl, nstep=nstep)

            run()
            rate[str(n)] = worlds * nstep / (1e3 * best_of(run, 3))
    out["rollout_world_steps_per_ms"] = rate
    return out


def _with_steal(fn) -> dict:
    all0, steal0 = _stat()
    out = fn()
    all1, steal1 = _stat()
    out["steal_fraction"] = (steal1 - steal0) / max(1, all1 - all0)
    return out


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=None)
    p.add_argument("--jax", action="store_true", help="then again after jax starts a backend")
    p.add_argument("--steps", type=int, default=500, help="mj_step calls a yardstick")
    a = p.parse_args(argv)
    m = grasp_model()
    result = {"cpu": cpu_facts(), "before_jax": _with_steal(lambda: yardsticks(m, a.steps))}
    print("hostspeed cpu", json.dumps(result["cpu"]), flush=True)
    print("hostspeed before_jax", json.dumps(result["before_jax"]), flush=True)
    if a.jax:
        import jax
        import jax.numpy as jnp

        x = jnp.ones((2048, 2048))
        jax.jit(lambda x: x @ x)(x).block_until_ready()
        after = _with_steal(lambda: yardsticks(m, a.steps))
        after["device"] = str(jax.devices()[0].device_kind)
        after["process_threads"] = threading.active_count()
        status = _read("/proc/self/status") or ""
        found = re.search(r"^Threads:\s*(\d+)", status, re.M)
        after["os_threads"] = int(found.group(1)) if found else None
        result["after_jax"] = after
        print("hostspeed after_jax", json.dumps(after), flush=True)
    if a.out:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(json.dumps(result, indent=1) + "\n")
    return result


if __name__ == "__main__":
    main()
