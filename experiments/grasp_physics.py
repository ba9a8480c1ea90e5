"""grasp's physics settings against the scripted-grasp table (cmc_jax/envs/grasp.py's docstring):
for each setting, 32 scripted resets (seed 1, 8 steps: turn onto the glass, then close) and 64
worlds of uniform random actions over 50 steps, stepped with vmap_reset / vmap_step.

    python -m experiments.grasp_physics '{}' '{"substeps": 8}' '{"impl": "warp"}'
    python -m experiments.grasp_physics '{"impl": "mujoco"}'   # MuJoCo's C physics on the host

Each argument is a JSON dict of GraspEnv keywords (substeps, timestep, solver_iterations,
ls_iterations, impl); one JSON line per setting, also appended to --out if given. A setting that
costs less must keep 32/32 scripted successes and no NaN worlds to be worth timing on a GPU
(`bench --suite gpu --sections physics`).

`--launches` counts instead what MuJoCo Warp launches in a step of each setting (impl 'warp'
implied; `launches`): on a GPU that physics step is latency-bound (one world costs 87% of 20),
so its kernel count, which the CPU can count, predicts its cost there.

    python -m experiments.grasp_physics --launches '{}' '{"solver_iterations": 2}'
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import sys
import time

import jax
import numpy as np

from cmc_jax.envs import grasp

SCRIPTED, RANDOM, RANDOM_STEPS = 32, 64, 50


def _rollout(step, state, actions) -> dict[str, np.ndarray]:
    """Each world's outcome at its first done: success, toppled; and whether qpos went NaN."""
    n = state.done.shape[0]
    ended, out = np.zeros(n, bool), {k: np.zeros(n, bool) for k in ("success", "toppled", "nan")}
    for action in actions:
        state = step(state, action(state))
        for k in ("success", "toppled"):
            out[k] |= (np.asarray(state.metrics[k]) > 0) & ~ended
        out["nan"] |= ~np.isfinite(np.asarray(state.data.qpos)).all(-1)
        ended |= np.asarray(state.done) > 0
    return out


def table_row(settings: dict) -> dict:
    t0 = time.perf_counter()
    env = grasp.GraspEnv(reward="sparse", pixels=False, worlds=RANDOM, **settings)
    reset, step = jax.jit(env.vmap_reset), jax.jit(env.vmap_step)
    s = _rollout(
        step,
        reset(jax.random.split(jax.random.PRNGKey(1), SCRIPTED)),
        [lambda st: env.scripted_action(st.obs["state"])] * 8,
    )
    acts = jax.random.uniform(jax.random.PRNGKey(3), (RANDOM_STEPS, RANDOM, 2), minval=-1)
    r = _rollout(
        step,
        reset(jax.random.split(jax.random.PRNGKey(2), RANDOM)),
        [lambda st, a=a: a for a in acts],
    )
    return {
        "settings": settings,
        "scripted_success": int(s["success"].sum()),
        "scripted_toppled": int(s["toppled"].sum()),
        "random_success": round(float(r["success"].mean()), 3),
        "random_toppled": round(float(r["toppled"].mean()), 3),
        "random_nan_worlds": int(r["nan"].sum()),
        "seconds": round(time.perf_counter() - t0, 1),
        "device": jax.devices()[0].device_kind,
    }


def launches(settings: dict, worlds: int = 4, steps: int = 5) -> dict:
    """What MuJoCo Warp launches in one env step of `settings` (impl 'warp'), uniform random
    actions, `worlds` worlds, averaged over `steps` steps after one: wp.launch / wp.launch_tiled
    calls by kernel. A launch of an empty grid (a feature the model lacks: flex, tendons,
    equality constraints, sensors) is counted apart; Warp returns from those without
    launching. The solver's loop runs until it converges (iterations caps it), so its kernels
    a step are a mean, not a multiple of the substeps. Beside the launches: wp.copy calls and
    arrays zeroed or filled (zero_, fill_; a memcpy or memset on a card, not a kernel of Warp's
    own), by the function that asked, as `copies` and `zeroings`."""
    import warp as wp  # the caller asked for Warp: import it only here

    counts, empty = collections.Counter(), collections.Counter()
    copies, zeroings = collections.Counter(), collections.Counter()

    warp_dir = os.path.dirname(wp.__file__)

    def caller() -> str:
        """The first function outside Warp that asked (wp.zeros fills, wp.clone copies)."""
        frame = sys._getframe(2)  # the caller of the patched function
        while frame.f_back and frame.f_code.co_filename.startswith(warp_dir):
            frame = frame.f_back
        name = os.path.splitext(os.path.basename(frame.f_code.co_filename))[0]
        return f"{name}.{frame.f_code.co_name}"

    def counting_copy(copy):
        def wrapped(*args, **kw):
            copies[caller()] += 1
            return copy(*args, **kw)

        return wrapped

    def counting_fill(fill):
        def wrapped(self, *args, **kw):
            if self.size and sys._getframe(1).f_code.co_name != "zero_":  # zero_ may fill_
                zeroings[caller()] += 1
            return fill(self, *args, **kw)

        return wrapped

    def counting(launch):
        def wrapped(kernel, dim=None, *args, **kw):
            size = int(np.prod(dim)) if isinstance(dim, tuple | list) else dim
            (empty if size == 0 else counts)[getattr(kernel, "key", str(kernel))] += 1
            if args:  # the grid and the inputs passed by position
                return launch(kernel, dim, *args, **kw)
            return launch(kernel, dim=dim, **kw)  # launch_tiled takes the grid by keyword only

        return wrapped

    env = grasp.GraspEnv(
        reward="sparse", pixels=False, worlds=worlds, **{**settings, "impl": "warp"}
    )
    reset, step = jax.jit(env.vmap_reset), jax.jit(env.vmap_step)
    state = reset(jax.random.split(jax.random.PRNGKey(1), worlds))
    acts = jax.random.uniform(jax.random.PRNGKey(3), (steps + 1, worlds, 2), minval=-1)
    saved = wp.launch, wp.launch_tiled, wp.copy, wp.array.zero_, wp.array.fill_
    wp.launch, wp.launch_tiled = counting(wp.launch), counting(wp.launch_tiled)
    wp.copy = counting_copy(wp.copy)
    wp.array.zero_, wp.array.fill_ = counting_fill(saved[3]), counting_fill(saved[4])
    try:
        state = step(state, acts[0])
        jax.block_until_ready(state.obs)
        for c in (counts, empty, copies, zeroings):
            c.clear()
        for a in acts[1:]:
            state = step(state, a)
            jax.block_until_ready(state.obs)
    finally:
        wp.launch, wp.launch_tiled, wp.copy, wp.array.zero_, wp.array.fill_ = saved

    def per_step(c):
        return {k: round(v / steps, 2) for k, v in c.most_common()}

    return {
        "settings": settings,
        "launches_per_step": round(sum(counts.values()) / steps, 1),
        "empty_per_step": sum(empty.values()) / steps,
        "physics_steps_per_step": 3 * round(env.dt / float(env.mj_model.opt.timestep)),
        "kernels": per_step(counts),
        "copies_per_step": sum(copies.values()) / steps,
        "zeroings_per_step": sum(zeroings.values()) / steps,
        "copies": per_step(copies),
        "zeroings": per_step(zeroings),
    }


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("settings", nargs="*", default=["{}"], help="JSON dicts of GraspEnv keywords")
    p.add_argument("--out", help="a JSON-lines file the rows are appended to")
    p.add_argument("--launches", action="store_true", help="count Warp's launches a step instead")
    a = p.parse_args(argv)
    for text in a.settings:
        row = (launches if a.launches else table_row)(json.loads(text))
        print(json.dumps(row), flush=True)
        if a.out:
            with open(a.out, "a") as f:
                f.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    main()
