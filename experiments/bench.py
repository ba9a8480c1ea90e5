"""Benchmarks: `python -m experiments.bench --suite {cpu,gpu} [--quick] --out FILE.json`.

Every figure is the median of repeated runs after a warm-up call, with `block_until_ready`; the
compile time of each program is reported separately. The JSON names the machine and the device.
Each row also carries its floor, max(FLOPs / matmul rate, bytes / bandwidth, launches x launch
latency), with the rates measured first in the same process (set_limits, experiments/floors.py).
Sections (see BENCHMARKS.md for the latest table):
  env       env steps/s with and without rendering at several batch sizes; ms per rendered frame
  updates   actor-critic and model updates/s (paper, fast) at batch 256; FLOPs (XLA cost analysis)
            and the achieved fraction of the device's measured matmul rate (MFU)
  breakdown one update taken apart (encoder, decoder, whole) per dtype and decoder upsampling;
            on a GPU also the optimised HLO of each update, in hlo/ beside --out
  pack      breakdown of the stride-1 presets' updates (authors, paper) at conv_pack 1 / 2 / 4
            (batch 256 on a GPU, fp32 and bf16; batch 32 and fp32 on a CPU)
  planner   planner latency per call (H = 3, K = 10), single and vmapped
  loops     each part of an update alone against inside a lax.scan (XLA:CPU's gradient convs
            in loops, jax-ml/jax#12868)
  train     env steps/s of the whole episode program for 1 and 5 seeds (vmap, map), per preset
  readings  seconds an episode of each reading (paper, authors) on state, 1 to 80 runs
  readingspixels  the same for the authors' pixel runs (a GPU's), 1 to 20 runs, map and vmap
  table     the README's preset table: each preset x task x obs as one program of 20 runs (a
            setting's 4 algos x 5 seeds, the axis `auto` picks), and the hours of its protocol
            (--cells picks cells by PRESET:TASK:OBS[:IMPL] patterns)
  stepparts the acting step of 20 authors pixel runs taken apart (physics, OpenGL rendering per
            render thread count and Warp's ray tracer, encoder, action choice with the planner's
            loops and unrolled, replay write), then whole with each lever; grasp on Warp's
            physics too where warp-lang imports (GPU)
  phaseparts the authors' learning phase taken apart (critic, actor-only and model steps on one
            minibatch; one run's phase and 20 runs' one after another), each against the phase
            that encoded the minibatch again at every actor and model step
  convlayers each conv of the fast autoencoder alone, forward and backward: XLA's conv against
            space-to-depth (strided convs), im2col matmuls, Pallas kernels, channels padded
            to 8, the output conv packed
  forms     the fast update with its convs in each form of FORMS (XLA's, space-to-depth,
            im2col, Pallas, channels padded; the output conv on the packed map): the same
            network each
  profile   the fast and authors updates' device time per CUDA kernel (jax.profiler)
  memory    replay bytes per transition; peak device memory of a 5-seed paper run (GPU)
  compile   compile time of the episode program
  peer      the same pixel DDPG update in PyTorch on the same device (if torch is importable)
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import datetime
import fnmatch
import functools
import importlib.util
import itertools
import json
import math
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from cmc_jax import agents, envs, networks, pallas_conv, replay, runner, runs, tasks, train
from cmc_jax import config as C
from cmc_jax.agents import common as agents_common
from cmc_jax.cmc import model as latent_model
from cmc_jax.cmc import planner
from cmc_jax.envs import grasp
from experiments import floors, hostspeed

RESULT: dict = {}
OUT_PATH: str | None = None
LIMITS: dict | None = None
"""The device's measured matmul rates, bandwidth and launch latency (floors.machine_limits), set
by main(): each row then carries its floor (floors.row_floor) and its time as a multiple of it."""
TRAIN_ROWS: dict[tuple, list[dict]] = {}
"""bench_train's recorded rows by (preset, task, agent overrides, T): a 1-seed row and the
multi-seed rows of the same run give cost_vs_1_seed whichever call measured them first."""


def log(*a):
    print(*a, file=sys.stderr, flush=True)


def record(section: str, row: dict) -> dict:
    """Keep a figure and rewrite the JSON at once, so a run cut short keeps what it measured."""
    RESULT.setdefault(section, []).append(row)
    log(section, row)
    save()
    return row


def save() -> None:
    if OUT_PATH:
        os.makedirs(os.path.dirname(os.path.abspath(OUT_PATH)), exist_ok=True)
        with open(OUT_PATH, "w") as f:
            json.dump(RESULT, f, indent=2, default=float)


def timed(fn: Callable, *args, repeats: int = 5) -> tuple[float, float, Any]:
    """(compile seconds, median run seconds, the compiled executable) of fn on args, timed after
    one warm-up call. The executable is returned so that callers can run it again."""
    t0 = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    compile_s = time.perf_counter() - t0
    return compile_s, floors.median_time(compiled, *args, repeats=repeats), compiled


def flops_of(fn: Callable, *args) -> float:
    """FLOPs of one call of fn on args, from XLA:CPU's cost analysis of the lowered HLO.

    The count of a program does not depend on where it runs, but only the CPU's analysis counts
    convolutions: on a GPU they become cuDNN custom calls that count as 0 (the first H100 run
    reported 0.27 GFLOP for a 59 GFLOP update), and the GPU plugin (PJRT C API) has no
    pre-compile analysis at all. Lowering for the CPU backend is what makes the analysis the
    CPU's: the backend comes from the arguments' devices, so the arguments are replaced by
    shapes placed on the host CPU (lowering_platforms alone keeps the GPU backend, and every GPU
    run up to 2026-12-14 reported NaN). Lowering needs no execution, so this is cheap anywhere."""
    try:
        cpu = jax.local_devices(backend="cpu")[0]
        on_cpu = jax.sharding.SingleDeviceSharding(cpu)

        def spec(x):
            if not hasattr(x, "shape"):
                return x
            return jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=on_cpu)

        with jax.default_device(cpu):
            cost = jax.jit(fn).trace(*jax.tree.map(spec, args)).lower().cost_analysis()
    except Exception as e:  # say so, do not guess
        log(f"flops_of: no CPU cost analysis ({type(e).__name__}: {e})")
        return float("nan")
    if isinstance(cost, list):
        cost = cost[0]
    return float(cost.get("flops", float("nan"))) if cost else float("nan")


def device_info() -> dict:
    d = jax.devices()[0]
    return {
        "platform": d.platform,
        "device": getattr(d, "device_kind", str(d)),
        "host": platform.node(),
        "cpu_count": os.cpu_count(),
        "jax": jax.__version__,
        "date": datetime.date.today().isoformat(),
    }


def matmul_rate(n: int, dtype) -> float:
    """Measured FLOP/s of an n x n x n matmul: the ceiling MFU is reported against."""
    a = jnp.ones((n, n), dtype)
    _, s, _ = timed(lambda x: x @ x, a, repeats=5)
    return 2 * n**3 / s


# -- 1. env throughput ------------------------------------------------------------------------
def random_rollout(env, steps: int) -> Callable:
    """keys [B] -> (last rewards, per-step checksums): `steps` uniform random actions in every
    world, through env.vmap_reset / vmap_step (jax.vmap's, and the path Warp's shared contact
    buffer needs)."""

    def rollout(keys):
        s = env.vmap_reset(keys)

        def body(s, k):
            a = jax.random.uniform(k, (keys.shape[0], env.action_size), minval=-1)
            s = env.vmap_step(s, a)
            # Use every frame: XLA removes a pure callback whose result is unused.
            return s, sum(jnp.sum(v) for v in s.obs.values())

        s, checksums = jax.lax.scan(body, s, jax.random.split(keys[0], steps))
        return s.reward, checksums

    return rollout


def bench_env(batches, pixel_batches, steps) -> list[dict]:
    out = []
    for task in tasks.names():
        for pixels in (False, True):
            env = envs.make(task, pixels=pixels, episode_length=10**6)
            for b in pixel_batches if pixels else batches:
                rollout = random_rollout(env, steps)
                keys = jax.random.split(jax.random.PRNGKey(0), b)
                c, t, compiled = timed(rollout, keys, repeats=3)
                row = {
                    "task": task,
                    "pixels": pixels,
                    "batch": b,
                    "steps_per_s": b * steps / t,
                    "ms_per_step": 1e3 * t / steps,
                    "compile_s": c,
                    # for `steps` steps; pixels: the host's rendering is not in the floor
                    **floors.row_floor(compiled, rollout, (keys,), t, LIMITS),
                }
                same = (r for r in out if r["task"] == task and r["batch"] == b and not r["pixels"])
                base = next(same, None)
                if pixels and base is not None:
                    # Rendering cost per frame: the difference to the same batch without pixels.
                    row["ms_per_frame"] = (row["ms_per_step"] - base["ms_per_step"]) / b
                out.append(record("env", row))
    return out


def bench_physics(impls, batches, steps, settings=({},)) -> list[dict]:
    """grasp's physics step (state only, uniform random actions) under each backend (GraspEnv's
    impl) and setting: MuJoCo Warp and MuJoCo's C library on the host against MJX's JAX physics
    (issue 21). No floor here: XLA counts a Warp FFI call or a host callback as one opaque
    kernel."""
    out = []
    for impl in impls:
        for over in settings:
            for b in batches:
                try:
                    env = grasp.GraspEnv(
                        pixels=False, episode_length=10**6, impl=impl, worlds=b, **over
                    )
                except ImportError as e:  # warp-lang absent (the GPU image lacks it)
                    out.append(
                        record("physics", {"impl": impl, "batch": b, **over, "skipped": str(e)})
                    )
                    continue

                keys = jax.random.split(jax.random.PRNGKey(0), b)
                c, t, _ = timed(random_rollout(env, steps), keys, repeats=3)
                row = {
                    "impl": impl,
                    "batch": b,
                    **over,
                    "ms_per_step": 1e3 * t / steps,
                    "steps_per_s": b * steps / t,
                    "compile_s": c,
                }
                out.append(record("physics", row))
    return out


def bench_host_parts(batches, threads=(1,), steps: int = 50) -> list[dict]:
    """impl 'mujoco''s step taken apart (issue 21): what the host round trip alone costs a step
    (a scan of `steps` steps whose body sends the env's operands to the host and back through
    a pure_callback that does nothing: one packed float32 array each way, as the env sends
    them, against the six arrays each way it sent before, and against no callback at all), and
    the host's physics alone (the callback's numpy and MuJoCo work, _HostPhases._run called
    directly, best of 5 x 20 calls) on each of `threads` host threads. Each state comes from 3
    steps of uniform random actions, so that some worlds close and check."""
    host = grasp.GraspEnv(pixels=False, impl="mujoco")._host  # the packed arrays' fields
    each = lambda sizes: [() if k == 1 else (k,) for k in sizes]  # noqa: E731  (as sent before)
    shapes = {
        "packed": ([(sum(host._in),)], [(sum(host._out),)]),
        "arrays": (each(host._in), each(host._out)),
        "none": ([(sum(host._in),)], []),
    }
    out = []
    for b in batches:
        for form, (ins, outs) in shapes.items():
            specs = [jax.ShapeDtypeStruct((b, *o), jnp.float32) for o in outs]
            zeros = [np.zeros(x.shape, np.float32) for x in specs]

            def body(carry, _, specs=specs, zeros=zeros):
                got = jax.pure_callback(lambda *_: zeros, specs, *carry) if specs else []
                total = sum((jnp.sum(g) for g in got), jnp.zeros(()))
                return tuple(c + total for c in carry), total

            carry = tuple(jnp.ones((b, *i), jnp.float32) for i in ins)
            loop = functools.partial(jax.lax.scan, body, length=steps)
            c, t, _ = timed(loop, carry, repeats=5)
            row = {"part": "round trip", "form": form, "batch": b, "ms_per_step": 1e3 * t / steps}
            out.append(record("host_parts", {**row, "compile_s": c}))
        for n in threads:
            env = grasp.GraspEnv(pixels=False, impl="mujoco", physics_threads=n)
            keys = jax.random.split(jax.random.PRNGKey(0), b)
            state = jax.jit(env.vmap_reset)(keys)
            step = jax.jit(env.vmap_step)
            for k in jax.random.split(keys[0], 3):
                state = step(state, jax.random.uniform(k, (b, 2), minval=-1.0))
            d = state.data
            rng = np.random.default_rng(0)
            target = rng.uniform(-1.0, 0.5, b).astype(np.float32)
            close = rng.uniform(size=b) < 0.5
            args = [np.asarray(x) for x in (d.qpos, d.qvel, d.time)] + [target, target - 0.3, close]
            env._host._run(*args)  # the pool and MjData made
            run = functools.partial(env._host._run, *args)
            best = hostspeed.best_of(lambda run=run: [run() for _ in range(20)]) / 20
            row = {
                "part": "host physics",
                "batch": b,
                "physics_threads": n,
                "ms_per_step": 1e3 * best,
            }
            out.append(record("host_parts", row))
    return out


def bench_host_context(
    batches,
    threads=(1,),
    steps: int = 50,
    gap_ms: float = 1.0,
    pools=("in the program",),
    profile: int = 0,
) -> list[dict]:
    """impl 'mujoco''s jitted step against its callback's own time (issue 21): on an H100 the
    whole jitted step of 20 worlds took 2.18 ms on 8 host threads where the round trip alone
    (bench_host_parts) took 0.16 and the host's physics alone 0.97. Each row: a random rollout's
    step (random_rollout, as bench_physics times it), the callback as timed inside it (the
    host's work as the program meets it), and the same inputs handed to the callback directly,
    back to back and after `gap_ms` of sleep each (a host that idled while the device worked,
    as inside the program), so that the step splits into the callback's work, its context's
    cost and the rest. `pools`: where rollout's thread pool is made, "in the program" (on the
    first call, from XLA's callback thread, whose CPU affinity, priority and policy its threads
    inherit: each row says what the callback's thread had) or "first" (by a direct call from
    this thread before the program runs). `profile`: that many more rollouts under jax.profiler
    (_profile_or_error), each trace line's busy and span time a step beside its dearest events:
    on a card, how long the device works in a step and how long it waits."""
    out = []
    for b, n, pool in itertools.product(batches, threads, pools):
        env = grasp.GraspEnv(pixels=False, impl="mujoco", physics_threads=n, episode_length=10**6)
        host, inside, sent, where = env._host, [], [], {}
        call = host._call

        def timed_call(x, call=call, inside=inside, sent=sent, where=where):
            x = np.asarray(x)
            t0 = time.perf_counter()
            got = call(x)
            inside.append(time.perf_counter() - t0)
            sent.append(x.copy())
            if not where and hasattr(os, "sched_getaffinity"):  # this thread's (Linux)
                where["cpus"] = len(os.sched_getaffinity(0))
                where["nice"] = os.getpriority(os.PRIO_PROCESS, 0)
                where["policy"] = os.sched_getscheduler(0)
            return got

        keys = jax.random.split(jax.random.PRNGKey(0), b)
        if pool == "first":
            host.pool()
        host._call = timed_call
        compiled = jax.jit(random_rollout(env, steps)).lower(keys).compile()
        jax.block_until_ready(compiled(keys))
        walls = []
        for _ in range(3):
            inside.clear()
            sent.clear()
            t0 = time.perf_counter()
            jax.block_until_ready(compiled(keys))
            walls.append(time.perf_counter() - t0)
        ms = lambda xs: 1e3 * float(np.mean(xs))  # noqa: E731
        direct = {"back to back": [], "after a gap": []}
        for form, gap in (("back to back", 0.0), ("after a gap", gap_ms / 1e3)):
            for x in sent:
                if gap:
                    time.sleep(gap)
                t0 = time.perf_counter()
                call(x)
                direct[form].append(time.perf_counter() - t0)
        row = {
            "batch": b,
            "physics_threads": n,
            "step_ms": 1e3 * float(np.median(walls)) / steps,
            "callback_in_program_ms": ms(inside),
            "callback_direct_ms": ms(direct["back to back"]),
            "callback_after_gap_ms": ms(direct["after a gap"]),
            "gap_ms": gap_ms,
            "pool_made": pool,
            **{f"callback_thread_{k}": v for k, v in where.items()},
        }
        if profile:
            prof = _profile_or_error(compiled, keys, calls=profile, top=8)
            row["profile_per_step"] = {
                line: {
                    "busy_ms": 1e-3 * p["busy_us"] / steps,
                    "span_ms": 1e-3 * p["span_us"] / steps,
                    "events": p["events"] / steps,
                    "top_ms": [[name, 1e-3 * t / steps, c / steps] for name, t, c in p["top"]],
                }
                for line, p in prof.items()
                if isinstance(p, dict)
            } or prof
        out.append(record("host_context", row))
    return out


# -- 2. update throughput ---------------------------------------------------------------------
def _synthetic_batch(obs_shape, dtype, action_size, b, key):
    k1, k2, k3, k4 = jax.random.split(key, 4)
    if dtype == jnp.uint8:
        obs = jax.random.randint(k1, (b, *obs_shape), 0, 256).astype(jnp.uint8)
        nxt = jax.random.randint(k2, (b, *obs_shape), 0, 256).astype(jnp.uint8)
    else:
        obs = jax.random.normal(k1, (b, *obs_shape))
        nxt = jax.random.normal(k2, (b, *obs_shape))
    return replay.Transition(
        obs=obs,
        action=jax.random.uniform(k3, (b, action_size), minval=-1),
        reward=jax.random.uniform(k4, (b,)),
        reward_ext=jnp.zeros((b,)),
        discount=jnp.ones((b,)),
        next_obs=nxt,
    )


def _pixel_agent(preset: str, **agent_over):
    """(cfg, obs_shape, agent, state, batch): a pixel agent of `preset` with `agent_over`
    replaced (convs fp32 and unpacked unless it says otherwise: PLAIN_CONVS), its initial state
    and a synthetic uint8 minibatch of cfg.agent.batch_size."""
    cfg = C.replace(C.preset(preset), agent={**PLAIN_CONVS, **agent_over})
    obs_shape = (*C.image_shape(cfg.env), 3)
    agent = agents.make_agent(cfg.agent, obs_shape, jnp.uint8, 3)
    state = agent.init(jax.random.PRNGKey(0))
    b = cfg.agent.batch_size
    batch = _synthetic_batch(obs_shape, jnp.uint8, 3, b, jax.random.PRNGKey(1))
    return cfg, obs_shape, agent, state, batch


def bench_updates(
    presets,
    peak,
    dtype_name,
    with_peer,
    dtypes=("float32",),
    batch_size=256,
    s2d=False,
    model_rows=True,
) -> list[dict]:
    """The actor-critic update as training pays it (a scan of the preset's updates a step), per
    dtype in `dtypes`, plus (s2d, for a preset with strided convs) the last dtype again with
    agent.conv_s2d on: the same network (its losses are compared with float32's as bf16's
    are); then (model_rows, which needs float32 in `dtypes`: they are timed in it) the model
    update with s and s' encoded as one batch and apart, and (with_peer) the PyTorch peer."""
    if (model_rows or with_peer) and "float32" not in dtypes:
        raise ValueError(f"the model update and the peer are timed in float32, not in {dtypes}")
    out = []
    for name in presets:
        ac_ms, losses = {}, {}
        strided = max(C.preset(name).agent.conv_strides, default=1) > 1
        for dtype, on in [(d, False) for d in dtypes] + [(dtypes[-1], True)] * (s2d and strided):
            cfg, obs_shape, agent, state, batch = _pixel_agent(
                name, batch_size=batch_size, compute_dtype=dtype, conv_s2d=on
            )
            n = cfg.agent.updates_per_step or 1

            def ac(state, batch, n=n, agent=agent, lam=cfg.agent.lambda_rec):
                def body(s, _):
                    s, m = agent.update(s, batch, jax.random.PRNGKey(0))
                    return s, m["critic_loss"] + lam * m["rec_loss"]

                return jax.lax.scan(body, state, None, length=n)

            c, t, compiled = timed(ac, state, batch)
            # The same n updates from the same start: how far bf16 moves the losses.
            losses[dtype, on] = np.asarray(compiled(state, batch)[1])
            # One update's FLOPs: XLA's cost analysis (flops_of) counts a scan's body once, so
            # flops_of(ac) / n was n times too few (fixed 2026-12-18; BENCHMARKS.md's MFU
            # figures came from bench_breakdown's loop-free count and are not affected).
            flops = flops_of(agent.update, state, batch, jax.random.PRNGKey(0))
            row = {
                "preset": name,
                "what": "actor-critic update",
                "compute_dtype": dtype,
                "conv_s2d": on,
                "batch": batch_size,
                "updates_per_s": n / t,
                "ms_per_update": 1e3 * t / n,
                "gflop_per_update": flops / 1e9,
                "achieved_tflops": flops * n / t / 1e12,
                "mfu_vs_measured_matmul": flops * n / t / peak if peak else None,
                "peak_is": dtype_name,
                "compile_s": c,
                # the floor of the timed call, the scan of n updates, and its 15 kernels that
                # move the most bytes (the update is bandwidth-bound: what it would have to cut)
                **floors.row_floor(compiled, ac, (state, batch), t, LIMITS, dtype, dearest=15),
            }
            key = (dtype, on)
            if key != ("float32", False) and ("float32", False) in losses:
                ref = losses["float32", False]
                row["max_rel_loss_diff_vs_float32"] = float(
                    np.max(np.abs(losses[key] - ref) / np.maximum(np.abs(ref), 1e-8))
                )
                row["speedup_vs_float32"] = ac_ms["float32", False] / row["ms_per_update"]
            if on:
                row["speedup_vs_xla_convs"] = ac_ms[dtype, False] / row["ms_per_update"]
            ac_ms[key] = row["ms_per_update"]
            out.append(record("updates", row))
            if key == ("float32", False):  # the model update and the peer are timed in float32
                fp32 = cfg, agent, state
        if not (model_rows or with_peer):
            continue
        cfg, agent, state = fp32

        lm = latent_model.make_model(cfg.cmc, cfg.agent.latent_dim, 3)
        ms = latent_model.init_state(lm, cfg.cmc, jax.random.PRNGKey(2))
        upd = latent_model.make_model_update(lm, cfg.cmc)
        nm = cfg.cmc.model_updates_per_step or 1

        def model_steps(ms, state, batch, together, nm=nm, upd=upd, agent=agent):
            # As in training: encode s and s' with the current encoder (apart, as train.py
            # does, or as one batch of 2n: issue 21's A/B; on the 2-core CPU one batch was 3x
            # slower at n = 128), then update the model. Each iteration rolls the batch: the
            # same batch every time would let XLA hoist the (loop-invariant) encoding out of
            # the loop and time only the model.
            def body(ms, i):
                obs, nxt = (jnp.roll(x, i, axis=0) for x in (batch.obs, batch.next_obs))
                if together:
                    phi, phi_n = jnp.split(
                        agent.encode(state.params, jnp.concatenate([obs, nxt])), 2
                    )
                else:
                    phi, phi_n = agent.encode(state.params, obs), agent.encode(state.params, nxt)
                return upd(ms, phi, batch.action, phi_n, batch.reward_ext)

            return jax.lax.scan(body, ms, jnp.arange(nm))

        for together in (True, False) if model_rows else ():  # the peer may come alone
            fn, args = functools.partial(model_steps, together=together), (ms, state, batch)
            c, t, compiled = timed(fn, *args)
            row = {
                "preset": name,
                "what": "model update (incl. encoding s, s')",
                "encode_s_s_next": "one batch" if together else "apart (train.py)",
                "batch": batch_size,
                "updates_per_s": nm / t,
                "ms_per_update": 1e3 * t / nm,
                "compile_s": c,
                **floors.row_floor(compiled, fn, args, t, LIMITS),
            }
            out.append(record("updates", row))
        if with_peer:
            peer = bench_peer(cfg, obs_shape, n, ac_ms["float32", False])
            out.append(record("updates", {"preset": name, **peer}))
    return out


def bench_peer(cfg, obs_shape, n, ours_ms) -> dict:
    try:
        import torch

        from experiments import torch_peer
    except ImportError as e:
        return {"what": "peer", "skipped": f"torch not importable: {e}"}
    device = "cuda" if torch.cuda.is_available() else "cpu"
    s = torch_peer.time_updates(cfg.agent, obs_shape, 3, updates=n, device=device)
    row = {
        "what": "peer: PyTorch pixel DDPG update (same shapes, batch 256)",
        "torch": torch.__version__,
        "device": device,
        "ms_per_update": 1e3 * s,
        "ours_ms_per_update": ours_ms,
        "speedup_ours_vs_torch": 1e3 * s / ours_ms,
    }
    return row


# -- 2b. where one update's time goes ----------------------------------------------------------
def _encoder_grad(agent, p, obs):
    """d sum(f(obs)) / d encoder: the encoder's forward and backward pass."""
    return jax.grad(lambda e: jnp.sum(agent.encode(p.replace(encoder=e), obs)))(p.encoder)


def _decoder_grad(agent, p, phi):
    """d sum(g(phi)^2) / d decoder: the decoder's forward and backward pass."""
    return jax.grad(lambda d: jnp.sum(agent.decode(p.replace(decoder=d), phi) ** 2))(p.decoder)


MATERIALIZED = "repeat_materialized"
"""bench_breakdown's name for the 'repeat' decoder computed the old way (upsample, then conv)."""


@contextlib.contextmanager
def _network_forms(encoder: dict | None = None, decoder: dict | None = None):
    """Agents built inside get their encoder and decoder cloned with these attributes (the same
    network computed another way: the decoder's materialize, pack_output, form, the encoder's
    form), for A/Bs of one network's forms."""
    original = agents_common.make_networks

    def make(*args, **kw):
        nets = original(*args, **kw)
        if not isinstance(nets.encoder, networks.ConvEncoder):  # state runs: no convs
            return nets
        acting = nets.act_encoder  # the acting step's too, where the A/B changes the encoder
        if encoder:
            acting = (acting or nets.encoder).clone(**encoder)
        return dataclasses.replace(
            nets,
            encoder=nets.encoder.clone(**(encoder or {})),
            decoder=nets.decoder.clone(**(decoder or {})),
            act_encoder=acting,
        )

    agents_common.make_networks = make
    try:
        yield
    finally:
        agents_common.make_networks = original


def _materialized_repeat():
    """Agents built inside get 'repeat' decoders that build the upsampled map before each conv
    (networks.UpsampleConv's materialize): the same network, for the A/B against depth-to-space."""
    return _network_forms(decoder={"materialize": True})


FORMS = {  # bench_forms' rows: (encoder attributes, decoder attributes) of the fast autoencoder
    "xla": ({}, {}),
    "decoder pack_output": ({}, {"pack_output": True}),
    "all im2col": ({"form": "im2col"}, {"form": "im2col", "pack_output": True}),
    "decoder im2col + pack_output": ({}, {"form": "im2col", "pack_output": True}),
    "encoder s2d": ({"form": "s2d"}, {}),
    "encoder im2col": ({"form": "im2col"}, {}),
    "decoder im2col": ({}, {"form": "im2col"}),
    "encoder s2d, decoder pack_output": ({"form": "s2d"}, {"pack_output": True}),
    # conv_s2d's forms with every conv a Pallas kernel (networks' 'pallas' form)
    "all pallas + pack_output": ({"form": "pallas"}, {"form": "pallas", "pack_output": True}),
    # conv_s2d's forms with every conv's channels padded to 8 (networks' 'padded' form)
    "conv_s2d, channels padded": ({"form": "padded"}, {"form": "padded", "pack_output": True}),
}


def bench_forms(
    forms=tuple(FORMS), batch_size: int = 256, dtype: str = "bfloat16", runs: int = 5
) -> list[dict]:
    """The `fast` update (and its encoder forward, decoder forward + backward; `runs` updates
    under vmap) with the autoencoder's convs in each form of FORMS: the same network, the same
    parameters (tests/test_networks.py), computed as XLA's convs, space-to-depth, im2col,
    Pallas or channel-padded convs (networks.CONV_FORMS), or with the output conv on the last
    hidden conv's packed map."""
    out = []
    for label in forms:
        enc, dec = FORMS[label]
        with _network_forms(enc, dec):
            _, _, agent, state, batch = _pixel_agent(
                "fast", batch_size=batch_size, compute_dtype=dtype
            )
        p = state.params
        phi = agent.encode(p, batch.obs)
        keys = jax.random.split(jax.random.PRNGKey(0), runs)
        stack = lambda t: jax.tree.map(lambda v: jnp.stack([v] * runs), t)  # noqa: E731
        parts = {
            "encoder_forward": (agent.encode, (p, batch.obs), 1),
            "decoder_fwd_bwd": (functools.partial(_decoder_grad, agent), (p, phi), 1),
            "whole_update": (agent.update, (state, batch, keys[0]), 1),
            # `runs` runs' updates under vmap, as a seed_axis 'vmap' sweep runs them: XLA's
            # convs become grouped convs there, an im2col form batched matmuls
            f"whole_update_vmap{runs}": (
                jax.vmap(agent.update),
                (stack(state), stack(batch), keys),
                runs,
            ),
        }
        for part, (fn, args, per) in parts.items():
            fields = {"form": label, "part": part, "batch": batch_size, "dtype": dtype}
            out.append(_timed_part("forms", fields, fn, args, "ms_per_run", per, dtype))
    return out


def bench_actforms(
    runs: int,
    forms=("xla", "im2col"),
    axes=("map", "vmap"),
    renderer="gl",
    capacity=20_000,
    episodes=2,
) -> list[dict]:
    """The acting step of `runs` authors reach pixel runs (updates off: ACTING; the conv
    defaults, `renderer`'s frames, 50-step episodes) with the acting encoder's convs in each
    conv form (AgentConfig.act_conv_form, networks.CONV_FORMS: the same network), under each
    seed axis: under vmap the runs' own encoders become grouped convs (what seed_axis 'split'
    acts with), which an im2col or Pallas form computes as batched matmuls instead. Each row's
    `network_form` names its form; `capacity` is each run's replay in frames; a row's time is
    the median of `episodes` episodes. A form may come twice (e.g. first and last), to show how
    far the machine drifts in between."""
    over = {
        **ACTING,
        **AUTO_CONVS,
        "replay_capacity": capacity,  # frames a run: a step writes one, whatever the size
        "env.renderer": renderer,
    }
    out = []
    for form in forms:
        row = ("authors", "reach", {**over, "act_conv_form": form}, 50, "pixels")
        for r in bench_train([row], (runs,), episodes, axes):
            r["network_form"] = "encoder " + form
            r["ms_per_step"] = 1e3 * r["s_per_episode"] / r["episode_length"]
            log("actforms", form, r["seed_axis"], f"{r['ms_per_step']:.2f} ms a step")
            save()
            out.append(r)
    return out


HOST_THREADS = grasp.physics_threads_setting("auto", "gpu")
"""Host threads for grasp's impl 'mujoco' in the rows that time it: env.physics_threads' 'auto'
on a GPU (min(8, the CPUs)), on a CPU too, so that the CPU's rows time the threads as well."""

GOALS = {  # issue 21's goals, on one H100: (what, unit, goal)
    "reach": ("the acting step of 20 authors reach pixel runs", "ms a step", 1.5),
    "grasp": ("the acting step of 20 authors grasp pixel runs", "ms a step", 3.0),
    "update": ("the fast actor-critic update, batch 256, inside its scan", "ms an update", 1.22),
    "fast5": ("an episode of 5 fast reach pixel seeds, scaled to 50 steps", "s an episode", 1.5),
}
"""The update's goal is a third of its bf16 time when the issue was filed (3.65 ms, H200), and
within 3x of its floor; the others are the issue's own figures."""


def bench_goals(
    runs: int = 20,
    seeds: int = 5,
    episodes: int = 3,
    warp: bool = True,
    batch_size: int = 256,
    before: bool = True,
    rows: tuple[str, ...] = tuple(GOALS),
    grasp_on: tuple[str, ...] = ("device", "host"),
    host_threads: tuple[int, ...] = (HOST_THREADS,),
) -> list[dict]:
    """Issue 21's goal rows (GOALS) in one process, each row with `goal`, `x_goal` (its time over
    the goal) and its floor: the acting step of `runs` authors reach and grasp pixel runs
    (updates off, vmap, the conv defaults, 20K-frame replays; with `warp`, Warp's frames, and
    grasp on Warp's physics with its phases scanned, then unrolled: env.warp_phases; then grasp
    on MuJoCo's C physics on the host, env.impl 'mujoco', a row for each of `host_threads`;
    `grasp_on` picks the device's rows, the host's or both), the fast
    actor-critic update at the conv defaults inside its scan (bench_updates: bf16 with conv_s2d
    on a GPU), and an episode of `seeds` fast reach pixel seeds (10-step episodes times 5) at
    the defaults (seed_axis and conv_form 'auto': on a GPU, vmap with every conv in Pallas's
    form), then (with `before`) as the defaults were before conv_form: XLA's convs under map.
    `rows`: which of GOALS' keys to time (all by default)."""
    if unknown := set(rows) - set(GOALS):
        raise ValueError(f"no goal rows {sorted(unknown)}; GOALS has {list(GOALS)}")
    if unknown := set(grasp_on) - {"device", "host"}:
        raise ValueError(f"grasp_on {sorted(unknown)}: grasp's physics is 'device' or 'host'")
    out = []

    def goal(key, r, value):
        what, unit, g = GOALS[key]
        r.update(goal_row=what, goal_unit=unit, goal=g, value=value, x_goal=value / g)
        log("goals", key, f"{value:.3f} {unit}", f"goal {g}", f"{value / g:.2f}x the goal")
        save()
        out.append(r)

    frames = {"env.renderer": "warp"} if warp else {}
    acting = {**ACTING, **AUTO_CONVS, "replay_capacity": 20_000, **frames}
    physics = {"env.impl": "warp"} if warp else {}
    acting_rows = [("reach", {})]
    if "device" in grasp_on:
        acting_rows += [("grasp", physics)]
        acting_rows += [("grasp", {**physics, "env.warp_phases": "unrolled"})] * warp  # its A/B
    if "host" in grasp_on:  # MuJoCo's C physics on the host, its worlds on n host threads
        acting_rows += [
            ("grasp", {"env.impl": "mujoco", "env.physics_threads": n}) for n in host_threads
        ]
    for task, extra in [(t, x) for t, x in acting_rows if t in rows]:
        row = ("authors", task, {**acting, **extra}, 50, "pixels")
        for r in bench_train([row], (runs,), episodes, ("vmap",)):
            goal(task, r, 1e3 * r["s_per_episode"] / r["episode_length"])
    gpu = jax.devices()[0].platform == "gpu"
    dtype = "bfloat16" if gpu else "float32"
    peak = (LIMITS or {}).get("matmul_flops_per_s", {}).get(dtype)  # MFU against it
    if "update" in rows:
        ups = bench_updates(("fast",), peak, dtype, False, (dtype,), batch_size, gpu, False)
        ac = [r for r in ups if r["what"] == "actor-critic update" and r["conv_s2d"] == gpu][0]
        goal("update", ac, ac["ms_per_update"])
    if "fast5" not in rows:
        return out
    fast5 = [("the conv defaults", {}, "auto")]
    fast5 += [("the phase's inputs in its steps (before phase_inputs)", IN_STEPS, "auto")] * before
    fast5 += [("XLA's convs under map (the defaults before conv_form)", XLA_FORM, "map")] * before
    for label, extra, axis in fast5:
        fast = ("fast", "reach", {**AUTO_CONVS, **frames, **extra}, 10, "pixels")
        for r in bench_train([fast], (seeds,), episodes, (axis,), axis):
            r["network_form"] = label
            goal("fast5", r, 5 * r["s_per_episode"])
    return out


def bench_breakdown(
    presets, dtypes, upsamples, batch_size=256, hlo_dir=None, packs=(1,)
) -> list[dict]:
    """One actor-critic update taken apart: encoder forward, encoder forward and
    backward, decoder forward and backward, the whole update; per compute dtype, decoder
    upsampling (`MATERIALIZED`: 'repeat' computed by upsampling first) and conv_pack (maps
    packed by space-to-depth; stride-1 presets only). `hlo_dir`: also write the optimised HLO
    of each whole update there."""
    out = []
    for name, dtype, up, pack in itertools.product(presets, dtypes, upsamples, packs):
        stride_1 = set(C.preset(name).agent.conv_strides) == {1}
        if (up == MATERIALIZED and stride_1) or (pack > 1 and not stride_1):
            continue  # nothing is upsampled (the same program as 'repeat'), or nothing packs
        with _materialized_repeat() if up == MATERIALIZED else contextlib.nullcontext():
            _, _, agent, state, batch = _pixel_agent(
                name,
                batch_size=batch_size,
                compute_dtype=dtype,
                decoder_upsample="repeat" if up == MATERIALIZED else up,
                conv_pack=pack,
            )
        phi = agent.encode(state.params, batch.obs)
        p = state.params

        def enc_fwd(p, obs, agent=agent):
            return agent.encode(p, obs)

        parts = {
            "encoder_forward": (enc_fwd, (p, batch.obs)),
            "encoder_fwd_bwd": (functools.partial(_encoder_grad, agent), (p, batch.obs)),
            "decoder_fwd_bwd": (functools.partial(_decoder_grad, agent), (p, phi)),
            "whole_update": (agent.update, (state, batch, jax.random.PRNGKey(0))),
        }
        row = {"preset": name, "compute_dtype": dtype, "decoder_upsample": up}
        row.update(conv_pack=pack, batch=batch_size)
        for part, (fn, args) in parts.items():
            c, t, compiled = timed(fn, *args, repeats=10)
            row[f"{part}_ms"] = 1e3 * t
            row[f"{part}_gflop"] = flops_of(fn, *args) / 1e9
            fl = floors.row_floor(compiled, fn, args, t, LIMITS, dtype)
            row.update({f"{part}_{k}": v for k, v in fl.items()})
            if hlo_dir and part == "whole_update":
                os.makedirs(hlo_dir, exist_ok=True)
                path = os.path.join(
                    hlo_dir, f"update_{name}_{dtype}_{up}{f'_p{pack}' * (pack > 1)}.hlo.txt"
                )
                with open(path, "w") as f:
                    f.write(compiled.as_text())
        out.append(record("breakdown", row))
    return out


def _fast_conv_layers(batch: int, size: int = 84) -> list[tuple]:
    """(name, input shape, kernel shape, stride, pads, kind) of each conv of the `fast`
    autoencoder on size x size images: the encoder's three stride-2 convs (SAME's pads), the
    decoder's three 'repeat' convs as the one low-resolution conv each runs (subpixel_kernel:
    32 -> 128 channels, then depth-to-space) and its output conv at full resolution."""
    sizes = networks.conv_output_sizes(size, (2, 2, 2))  # 84, 42, 21, 11
    rows = []
    for i, (h, c) in enumerate(zip(sizes[:3], (3, 32, 32), strict=True)):
        pads = tuple(jax.lax.padtype_to_pads((h,), (3,), (2,), "SAME")[0])
        rows.append((f"encoder_{i}", (batch, h, h, c), (3, 3, c, 32), 2, pads, "strided"))
    for i, h in enumerate(sizes[3:0:-1]):
        rows.append((f"decoder_{i}", (batch, h, h, 32), (3, 3, 32, 128), 1, (1, 1), "subpixel"))
    rows.append(("output", (batch, size, size, 32), (3, 3, 32, 3), 1, (1, 1), "output"))
    return rows


def _conv_call(conv, s, pads, x, w):
    return conv(x, w, s, pads)


def _conv_loss(fwd, x, w, ct):
    """<fwd(x, w), ct>: a loss whose cotangent is ct, so the backward pass does a conv's work."""
    return jnp.sum((fwd(x, w) * ct).astype(jnp.float32))


def bench_convlayers(
    batch: int = 256, dtype: str = "bfloat16", size: int = 84, layers=None
) -> list[dict]:
    """Each conv of the `fast` autoencoder on size x size images alone (_fast_conv_layers; only
    those named in `layers`, if given), forward and forward + backward (the gradients of x and
    the kernel under a random cotangent), in each form of networks.conv_in_form ('xla', what the
    networks run by default; 's2d' for the strided ones; 'im2col', 'pallas', 'padded'), and the
    output conv on the last decoder conv's packed output ('packed', 'packed pallas', 'packed
    padded': packed_kernel in that form, then depth-to-space of 3 channels, where
    depth-to-space of 32 channels comes first in 'xla'). Where the update's convs lose their
    time (issue 21 point 3)."""
    dt = jnp.dtype(dtype)

    def in_form(form):
        def conv(x, w, s, pads):
            return networks.conv_in_form(x, w, s, (pads, pads), dt, form)

        return conv

    def packed_output(form):
        def conv(x, w, s, pads):  # x: the full-resolution map, given packed by 2
            wp, pp = networks.packed_kernel(w, 2)
            y = networks.conv_in_form(x, wp, 1, (pp, pp), dt, form)
            return networks.depth_to_space(y, 2)

        return conv

    out = []
    for name, xs, ws, s, pads, kind in _fast_conv_layers(batch, size):
        if layers is not None and name not in layers:
            continue
        kx, kw, kc = jax.random.split(jax.random.PRNGKey(0), 3)
        x = jax.random.normal(kx, xs, jnp.float32).astype(dt)
        w = jax.random.normal(kw, ws, jnp.float32) / math.sqrt(ws[0] * ws[1] * ws[2])
        forms = ["xla", "im2col"] + ["s2d"] * (kind == "strided") + ["pallas", "padded"]
        fns = {f: in_form(f) for f in forms}
        if kind == "output":
            for f in ("xla", "pallas", "padded"):
                fns["packed" if f == "xla" else f"packed {f}"] = packed_output(f)
        for label, conv in fns.items():
            a = (networks.space_to_depth(x, 2), w) if label.startswith("packed") else (x, w)
            fwd = functools.partial(_conv_call, conv, s, pads)
            ct = jax.random.normal(kc, jax.eval_shape(fwd, *a).shape, jnp.float32).astype(dt)
            fwd_bwd = jax.grad(functools.partial(_conv_loss, fwd), argnums=(0, 1))
            for part, f, fa in (("forward", fwd, a), ("fwd_bwd", fwd_bwd, (*a, ct))):
                fields = {"layer": name, "x": list(a[0].shape), "kernel": list(ws)}
                fields.update(stride=s, impl=label, part=part, dtype=dtype, batch=batch)
                if "pallas" in label:  # the kernels' tiling, which a sweep may have set
                    fields.update(_pallas_tiling())
                out.append(_timed_part("convlayers", fields, f, fa, "ms", 1, dtype))
    return out


def _profile_or_error(fn, *args, **kw) -> dict:
    """floors.kernel_profile(fn, *args, **kw), or {"error": its text} where it fails: a profiler
    the image lacks must not cost the GPU run its other rows."""
    try:
        return floors.kernel_profile(fn, *args, **kw)
    except Exception as e:
        return {"error": f"{type(e).__name__}: {e}"}


def bench_profile(batch: int = 256, calls: int = 10) -> list[dict]:
    """Where the GPU's time goes inside the updates issue 21 is about: jax.profiler's trace of
    `calls` calls, the device time a call summed per CUDA kernel (floors.kernel_profile), of
    the `fast` update (bf16) with XLA's convs and with conv_s2d, their encoder forward and
    decoder forward + backward, and of the `authors` update (the GPU defaults: bf16, packed by
    2, conv_s2d 'auto'). A row's `conv_s2d` says which form it timed."""
    out = []
    bf16 = {"compute_dtype": "bfloat16"}
    runs = (("fast", {**bf16, "conv_s2d": False}), ("fast", {**bf16, "conv_s2d": True}))
    for name, over in (*runs, ("authors", AUTO_CONVS)):
        cfg, _, agent, state, b = _pixel_agent(name, batch_size=batch, **over)
        p = state.params
        s2d = networks.s2d_setting(cfg.agent)
        parts = {"whole_update": (agent.update, (state, b, jax.random.PRNGKey(0)))}
        if name == "fast":
            phi = agent.encode(p, b.obs)
            parts["encoder_forward"] = (agent.encode, (p, b.obs))
            parts["decoder_fwd_bwd"] = (functools.partial(_decoder_grad, agent), (p, phi))
        for part, (fn, args) in parts.items():
            _, t, compiled = timed(fn, *args, repeats=10)
            ms = 1e3 * t
            prof = _profile_or_error(compiled, *args, calls=calls)
            row = {"preset": name, "conv_s2d": s2d, "part": part, "batch": batch, "ms": ms}
            row["profile"] = prof
            for line, r in prof.items() if "error" not in prof else ():
                log("profile", name, s2d, part, line, round(r["us"], 1), "us", r["events"])
                for kname, us, n in r["top"][:12]:
                    log("   ", round(us, 1), n, kname[:110])
            out.append(record("profile", row))
    return out


def bench_loops(preset: str = "fast", batch_size: int = 16, iters: int = 4) -> list[dict]:
    """Each part of one actor-critic update alone against the same part inside a lax.scan of
    `iters` steps (each step on a rolled batch, so that nothing is hoisted out of the loop).

    Training runs every update inside loops (the episode's scan, lax.map over runs, the learning
    phase's scan). On XLA:CPU the gradient convolutions there run 20-30x slower than alone,
    the forward ones do not (jax-ml/jax#12868: convolutions in a loop body); this section
    measures it, and would show a fix."""
    _, _, agent, state, batch = _pixel_agent(preset, batch_size=batch_size)
    p = state.params
    phi = agent.encode(p, batch.obs)
    parts = {
        "encoder_forward": (agent.encode, batch.obs),
        "encoder_grad": (functools.partial(_encoder_grad, agent), batch.obs),
        "decoder_forward": (agent.decode, phi),
        "decoder_grad": (functools.partial(_decoder_grad, agent), phi),
    }

    def total(tree):
        return sum(jnp.sum(v.astype(jnp.float32)) for v in jax.tree.leaves(tree))

    out = []
    for part, (fn, x) in parts.items():

        def alone(p, x, fn=fn):
            return total(fn(p, jnp.roll(x, 1, axis=0)))

        def looped(p, x, fn=fn):
            def body(c, i):
                return c + total(fn(p, jnp.roll(x, i, axis=0))), None

            return jax.lax.scan(body, jnp.float32(0), jnp.arange(iters))[0]

        _, t_alone, _ = timed(alone, p, x, repeats=3)
        _, t_loop, _ = timed(looped, p, x, repeats=1)
        row = {
            "preset": preset,
            "part": part,
            "batch": batch_size,
            "alone_ms": 1e3 * t_alone,
            "in_scan_ms_per_step": 1e3 * t_loop / iters,
            "scan_vs_alone": t_loop / iters / t_alone,
        }
        out.append(record("loops", row))
    return out


# -- 3. planner ---------------------------------------------------------------------------------
def bench_planner(batches) -> list[dict]:
    cfg = C.paper()
    lm = latent_model.make_model(cfg.cmc, 32, 3)
    mp = lm.init(jax.random.PRNGKey(0))
    agent = agents.make_agent(cfg.agent, (84, 84, 3), jnp.uint8, 3)
    params = agent.init(jax.random.PRNGKey(1)).params

    def one(phi):
        a, _ = planner.plan(
            lm,
            mp,
            lambda p: agent.act(params, p[None])[0],
            phi,
            horizon=cfg.cmc.horizon,
            iters=cfg.cmc.plan_iters,
            lr=cfg.cmc.plan_lr,
            r_star=cfg.cmc.r_star,
        )
        return a

    out = []
    for b in batches:
        phi = jax.random.normal(jax.random.PRNGKey(2), (b, 32))
        c, t, compiled = timed(jax.vmap(one), phi, repeats=20)
        row = {"batch": b, "H": 3, "K": 10, "ms_per_call": 1e3 * t, "compile_s": c}
        row.update(floors.row_floor(compiled, jax.vmap(one), (phi,), t, LIMITS))
        out.append(record("planner", row))
    return out


# -- 4-6. whole training, memory, compile --------------------------------------------------------
def train_row_config(
    name: str,
    task: str,
    over: dict,
    episode_length: int | None = None,
    obs: str | None = None,
    *,
    seeds: int = 1,
) -> C.Config:
    """The config of one bench_train row: preset `name` on `task`, with `over`'s agent fields
    (bare names) and env / cmc fields ("env.impl", "cmc.model_updates_per_step")."""
    sections = {"agent": {}, "env": {"task": task}, "cmc": {}}
    for k, v in over.items():
        section, field = k.split(".", 1) if "." in k else ("agent", k)
        if section not in sections:
            raise ValueError(f"override {k!r}: env.FIELD or cmc.FIELD, or a bare agent field")
        sections[section][field] = v
    if episode_length is not None:
        sections["env"]["episode_length"] = episode_length
    if obs is not None:
        sections["env"]["obs"] = obs
    return C.replace(C.preset(name), **sections, train={"seeds": seeds})


def bench_train(
    programs, seeds_list, episodes, axes=("vmap",), one_axis="vmap", mixed=False, profile=0
) -> list[dict]:
    """programs: (preset, task[, overrides[, episode length[, obs]]]); a shorter episode times
    the same per-step cost where a whole one would take minutes (the paper preset). Overrides
    are agent fields, or "cmc.FIELD" / "env.FIELD" for the other sections (e.g. acting alone:
    {"updates_per_step": 0, "actor_updates": 0, "cmc.model_updates_per_step": 0}; grasp on
    Warp: {"env.impl": "warp"}, whose contact buffer is sized for the row's runs). An axis of
    'auto' times what the runner would pick (runs.resolve_seed_axis). One-run rows use
    `one_axis`: vmap by default (one run batches nothing), map for rows whose warm-up never ends
    (acting only), since under vmap the warm-up's cond becomes a select that runs the updates.

    Convs are fp32 and unpacked (PLAIN_CONVS) unless a row overrides them: the A/B rows name
    what they change; {"compute_dtype": "auto", "conv_pack": "auto"} times the runner's defaults
    (each row names what they resolved to). Warm-up is 1 transition unless a row overrides it:
    the timed episodes are the first of a fresh program, and warm-up steps skip the updates
    (under map), so with a preset's warm-up (fast: 10 episodes) they would time the env alone.
    `mixed`: the program of a sweep whose runs differ in actor rule, CMC and reward (both actor
    losses, the planner and both rewards computed, each run's chosen by select), as a setting's
    4 algos x 5 seeds run; else the preset's one algo (CACLA+CMC) specialised.
    `profile`: that many more episodes under jax.profiler (floors.kernel_profile): the row's
    `profile` holds the device lines' kernel time, busy time (their union) and span a step,
    and their dearest kernels, so a row's time splits into kernels and the gaps between them."""
    out = []
    for name, task, *rest in programs:
        over = {**PLAIN_CONVS, "warmup_steps": 1, **(rest[0] if rest else {})}
        for seeds, axis in [(n, a) for n in seeds_list for a in (axes if n > 1 else (one_axis,))]:
            cfg = train_row_config(name, task, over, *rest[1:], seeds=seeds)
            # the form the runner's program of this many runs learns in (one run: XLA's)
            cfg = runner.program_config(cfg, seeds, jax.default_backend())
            program = train.make_program(cfg, mixed=mixed, worlds=seeds)
            fn = runs.episode_fn(program, 1, axis)
            state = runs.init_seeds(program, 0, seeds)
            t0 = time.perf_counter()
            traced = fn.trace(state)
            fn_c = traced.lower().compile()
            compile_s = time.perf_counter() - t0
            state, m = fn_c(state)
            jax.block_until_ready(m)
            times = []
            axis = runs.program_seed_axis(program, axis)
            for _ in range(episodes):
                t0 = time.perf_counter()
                state, m = fn_c(state)
                jax.block_until_ready(m)
                times.append(time.perf_counter() - t0)
            t = statistics.median(times)
            T = cfg.env.episode_length
            key = (name, task, tuple(sorted(over.items())), T, cfg.env.obs)
            dtype, pack = "float32", 1  # state observations: no convs
            act_form = learn_form = None
            if cfg.env.obs == "pixels":
                dtype, pack = networks.conv_settings(cfg.agent, program.obs_spec.shape[-3:-1])
                act_form = networks.act_form_setting(cfg.agent)
                learn_form = networks.conv_form_setting(cfg.agent)
            row = {
                "preset": name,
                "task": task,
                "obs": cfg.env.obs,
                **over,
                "compute_dtype": dtype,  # 'auto' resolved (the ask stays in the row's key)
                "conv_pack": pack,
                "conv_s2d": cfg.env.obs == "pixels" and networks.s2d_setting(cfg.agent),
                "act_conv_form": act_form,
                "learn_conv_form": learn_form,
                "phase_inputs": train.phase_inputs_setting(cfg.agent),
                # what pallas_conv's kernels ran with, where a form is Pallas's (a sweep sets them)
                "pallas_tiling": _pallas_tiling() if "pallas" in (act_form, learn_form) else None,
                "seeds": seeds,
                "mixed": mixed,
                "seed_axis": axis,
                "episode_length": T,
                "s_per_episode": t,
                "env_steps_per_s": seeds * T / t,
                "compile_s": compile_s,
                "replay_bytes_per_transition": _replay_bytes(state)
                / seeds
                / cfg.agent.replay_capacity,
                # pixels: the host's rendering is not in the floor; the 25 kernels that move
                # the most bytes (their names are the profile's for XLA's fusions)
                **floors.row_floor(fn_c, traced.jaxpr, (), t, LIMITS, dtype, dearest=25),
            }
            same_run = TRAIN_ROWS.setdefault(key, [])
            one = [r["s_per_episode"] for r in same_run + [row] if r["seeds"] == 1]
            for r in same_run + [row]:  # earlier multi-seed rows get it once the 1-seed row exists
                if one and r["seeds"] > 1:
                    r["cost_vs_1_seed"] = r["s_per_episode"] / one[0]
            same_run.append(row)
            stats = jax.devices()[0].memory_stats() or {}
            if "peak_bytes_in_use" in stats:
                row["peak_device_gib"] = stats["peak_bytes_in_use"] / 2**30
            if profile:
                row["profile"] = _step_profile(fn_c, state, profile, T)
                state = None  # donated to the profiled episodes
            out.append(record("train", row))
            del state
    return out


def _pallas_tiling() -> dict:
    """pallas_conv's module settings, which a Pallas-form row's kernels were traced with."""
    return pallas_conv.settings()


def _step_profile(episode, state, calls: int, steps: int) -> dict:
    """floors.kernel_profile of `calls` episodes of a bench_train program (each donating its
    state to the next), in ms a step: each device line's kernel time, busy time and span, and
    its 40 dearest kernels (12 until 2026-12-24 late: 57% of the 5-seed fast step's kernel time,
    too few to say where the rest goes); an error's text instead when the image has no
    profiler."""
    prof = _profile_or_error(episode, state, calls=calls, top=40, carry=True)
    if "error" in prof:
        return prof
    out = {}
    for line, r in prof.items():
        out[line] = {
            "kernel_ms_per_step": r["us"] / 1e3 / steps,
            "busy_ms_per_step": r["busy_us"] / 1e3 / steps,
            "span_ms_per_step": r["span_us"] / 1e3 / steps,
            "events_per_step": r["events"] / steps,
            "top_us_per_step": [[n, us / steps, k / steps] for n, us, k in r["top"]],
        }
        log("train profile", line, {k: round(v, 4) for k, v in out[line].items() if "top" not in k})
        for n, us, k in out[line]["top_us_per_step"][:8]:
            log("   ", round(us, 1), "us", round(k, 2), n[:100])
    return out


ACTING = {"updates_per_step": 0, "actor_updates": 0, "cmc.model_updates_per_step": 0}
"""bench_train overrides of a program that acts and never learns (issue 21's per-step path)."""


def _timed_part(
    section: str, fields: dict, fn: Callable, args: tuple, unit: str, per: int, dtype="float32"
) -> dict:
    """A row of a taken-apart section: `fields`, fn's median time on args in ms per `per` (its
    `unit`), its compile time and floor; recorded under `section`."""
    compile_s, t, compiled = timed(fn, *args, repeats=5)
    floor = floors.row_floor(compiled, fn, args, t, LIMITS, dtype)
    row = {**fields, unit: 1e3 * t / per, "compile_s": compile_s, **floor}
    return record(section, row)


def _over_steps(body: Callable, steps: int) -> Callable:
    """carry -> carry after `steps` calls of body(carry, t) in a lax.scan: a part of a step timed
    the way the episode runs it (t varies the input, so nothing is hoisted out of the loop)."""

    def run(carry):
        return jax.lax.scan(lambda c, t: (body(c, t), None), carry, jnp.arange(steps))[0]

    return run


def bench_stepparts(
    preset: str = "authors",
    task: str = "reach",
    runs_n: int = 20,
    steps: int = 50,
    threads=(1, 2, 4, 8),
    impl: str = "jax",
    whole: bool = True,
) -> list[dict]:
    """Issue 21's per-step path taken apart: each part of the acting step of `runs_n` pixel runs
    under vmap, alone, `steps` times in a scan (ms a step of all runs, with its floor): physics
    alone; physics and rendering, drawn by OpenGL on each count of `threads` host threads
    (env.render_threads) and, where warp-lang imports, by MuJoCo Warp's ray tracer on the
    device (env.renderer 'warp'); the encoder on the runs' frames; the action choice (actor,
    planner, noise), with the planner's loops and unrolled (cmc.plan_unroll); the replay write.
    Then (`whole`) the whole acting step (bench_train, the updates off) as the runner runs it,
    and with the levers these rows time.
    fp32 unpacked convs (PLAIN_CONVS), as step20's rows; the rendering's host time is in the
    rows but not in their floors. The replay row writes a ring of steps + 1 slots, and its time
    includes one copy of it (the timed call's input is not donated): at most twice the writes."""
    grasp_kw = {"impl": impl, "worlds": runs_n} if impl != "jax" else {}
    if grasp_kw and task != "grasp":
        raise ValueError(f"impl {impl!r} is grasp's only")
    small = {**PLAIN_CONVS, **ACTING, "replay_capacity": 2000, "warmup_steps": 1}
    out = []

    def row(part, fn, args, **extra):
        fields = {"preset": preset, "task": task, "impl": impl, "runs": runs_n, "part": part}
        r = _timed_part("stepparts", {**fields, **extra}, fn, args, "ms_per_step", steps)
        log("stepparts", part, extra or "", f"{r['ms_per_step']:.3f} ms a step of {runs_n} runs")
        out.append(r)
        return r

    keys = jax.random.split(jax.random.PRNGKey(0), runs_n)
    state_env = envs.make(task, pixels=False, episode_length=10**6, **grasp_kw)
    physics = row("physics", random_rollout(state_env, steps), (keys,))
    warp = importlib.util.find_spec("warp") is not None
    drawers = [{"render_threads": n} for n in threads] + warp * [{"renderer": "warp"}]
    for drawer in drawers:
        env = envs.make(task, pixels=True, episode_length=10**6, **drawer, **grasp_kw)
        r = row("physics + render", random_rollout(env, steps), (keys,), **drawer)
        r["render_ms_per_frame"] = (r["ms_per_step"] - physics["ms_per_step"]) / runs_n

    programs = {}
    for unroll in (False, True):
        over = {**small, "cmc.plan_unroll": unroll, **({"env.impl": impl} if grasp_kw else {})}
        cfg = train_row_config(preset, task, over, steps, "pixels", seeds=runs_n)
        programs[unroll] = train.make_program(cfg, worlds=runs_n)
    program = programs[False]
    state = runs.init_seeds(program, 0, runs_n)
    obs = program.env.vmap_reset(keys).obs[program.obs_key]
    encode = jax.vmap(program._encode1)
    phi = encode(state.agent.params, obs)

    def encode_steps(params, frames):
        def body(carry, t):
            frames, acc = carry
            return frames ^ t.astype(jnp.uint8), acc + encode(params, frames)

        return _over_steps(body, steps)((frames, jnp.zeros_like(phi)))

    row("encode", encode_steps, (state.agent.params, obs))
    for unroll, prog in programs.items():

        def choose_steps(st, phi, prog=prog):
            def body(p, t):
                k = jax.vmap(jax.random.fold_in, (0, None))(keys, t)
                action, _, _ = jax.vmap(prog._choose_action)(st, p, k)
                return p + 1e-3 * jnp.sum(action, -1, keepdims=True)

            return _over_steps(body, steps)(phi)

        row("choose action (actor, planner, noise)", choose_steps, (state, phi), unroll=unroll)

    def add_steps(rb, frames):
        def body(rb, t):
            a = jnp.full((runs_n, program.env.action_size), 0.1)
            z = jnp.zeros((runs_n,))
            return jax.vmap(replay.add)(rb, frames ^ t.astype(jnp.uint8), a, z, z, z + 1.0)

        return _over_steps(body, steps)(rb)

    # A ring of `steps + 1` slots, not the run's: the scan's carry is written in place, but the
    # timed call copies its (not donated) input once, and that copy should not outweigh the
    # writes (a write's cost does not depend on the ring's size: one slice, dynamic_update_slice).
    def ring(o):  # its s_0 written, as the runner's first add finds it
        rb = replay.init(steps + 1, o.shape, o.dtype, program.env.action_size)
        return replay.start_episode(rb, o)

    row("replay add", add_steps, (jax.vmap(ring)(obs), obs), ring_slots=steps + 1)
    del state
    if whole:
        # the planner's loops unless a lever unrolls them ('auto' would unroll them on a GPU)
        act = {**ACTING, "replay_capacity": 20000, "cmc.plan_unroll": False}
        act.update({"env.impl": impl} if grasp_kw else {})
        # The likeliest levers first: a command cut short keeps the rows it finished.
        levers = [{}]
        if warp:
            levers += [{"env.renderer": "warp"}, {"env.renderer": "warp", "cmc.plan_unroll": True}]
        levers += [{"cmc.plan_unroll": True}]
        levers += [{"env.render_threads": n} for n in threads if n > 1]
        if max(threads) > 1:
            levers += [{"cmc.plan_unroll": True, "env.render_threads": max(threads)}]
        for lever in levers:
            for r in bench_train([(preset, task, {**act, **lever}, steps, "pixels")], (runs_n,), 3):
                r["part"] = "whole acting step"
                r["ms_per_step"] = 1e3 * r["s_per_episode"] / steps
                name = lever or "OpenGL, loops"
                log("stepparts whole", name, f"{r['ms_per_step']:.3f} ms a step")
                out.append(r)
    save()
    return out


def _repeat(fn: Callable, carry, n: int):
    """carry after n calls of fn(carry) in a lax.scan (a phase's steps, as the trainer runs)."""
    return jax.lax.scan(lambda c, _: (fn(c), None), carry, None, length=n)[0]


@dataclasses.dataclass(frozen=True)
class _PhaseSteps:
    """The authors' phase's three scans on one minibatch `b`, each either computing what it
    reads of `b` once (as the trainer does since 2026-12-23) or, with `each`, at every step (as
    it did before: the critic steps' y, the actor-only and model steps' 2 encoder passes)."""

    program: train.Program
    key: jax.Array

    def critic(self, s, b, each=False):
        agent, n = self.program.agent, self.program.cfg.agent.updates_per_step
        y = None if each else agent.critic_target(s, b)
        return _repeat(lambda x: agent.update_critic(x, b, self.key, y)[0], s, n)

    def actor(self, s, b, each=False):
        agent, n = self.program.agent, self.program.cfg.agent.actor_updates
        inputs = None if each else agent.actor_inputs(s, b)
        return _repeat(lambda x: agent.update_actor(x, b, self.key, inputs)[0], s, n)

    def model(self, m, params, b, each=False):
        p = self.program
        update_model = latent_model.make_model_update(p.latent_model, p.cfg.cmc)

        def latents():
            return p.agent.encode(params, b.obs), p.agent.encode(params, b.next_obs)

        fixed = None if each else latents()

        def step(m):
            phi, phi_next = latents() if each else fixed
            return update_model(m, phi, p.action_scale * b.action, phi_next, b.reward_ext)[0]

        return _repeat(step, m, p.cfg.cmc.model_updates_per_step)


def _phase_latents_each_step(program: train.Program) -> Callable:
    """The authors' learning phase as it ran before 2026-12-23 (the baseline of bench_phaseparts'
    A/B): each step encodes the phase's one minibatch again (_PhaseSteps with `each`) instead of
    reading what was computed once. The same phase otherwise (tests/test_train.py checks the
    trainer's against a by-hand phase, and this one against the trainer's)."""

    def phase(state, key):
        a, steps = program.cfg.agent, _PhaseSteps(program, key)
        batch = replay.sample(state.replay, jax.random.split(key, 4)[3], a.batch_size)
        s = steps.actor(steps.critic(state.agent, batch, True), batch, True)
        s = program.agent.update_targets(s)
        return s, steps.model(state.model, s.params, batch, True)

    return phase


def bench_phaseparts(
    preset: str = "authors",
    task: str = "reach",
    runs_n: int = 20,
    batch_size: int | None = None,
    parts: bool = True,
) -> list[dict]:
    """The learning phase of the `authors` reading (learn_every='episode': one minibatch, critic
    steps, actor-only steps, model steps, targets) taken apart, with the runner's conv defaults
    (AUTO_CONVS) and the preset's one algo (CACLA+CMC): one run's phase, its three scans alone,
    and the phases of `runs_n` runs one after another (lax.map, as seed_axis 'split' runs them),
    each against the phase that encoded the minibatch again at every actor and model step
    (_phase_latents_each_step). ms a phase (of one run, or of all runs), with floors.
    `batch_size`: the preset's unless given (the CPU's rows: a smaller one); `parts` False: the
    `runs_n` rows only."""
    over = {**AUTO_CONVS, "replay_capacity": 2000}
    over.update({} if batch_size is None else {"batch_size": batch_size})
    cfg = train_row_config(preset, task, over, 50, "pixels")
    if (
        cfg.agent.learn_every != "episode"
        or not cfg.agent.reuse_minibatch
        or cfg.agent.actor_updates is None
    ):
        raise ValueError(
            f"{preset!r}: the phase of one minibatch and actor-only steps is the authors' reading"
        )
    program = train.make_program(cfg)
    state = jax.jit(program.act_episode)(program.init(jax.random.PRNGKey(0)))[0]  # 50 transitions
    a, c = cfg.agent, cfg.cmc
    dtype, pack = networks.conv_settings(a, program.obs_spec.shape[-3:-1])
    key = jax.random.PRNGKey(1)
    batch = replay.sample(state.replay, key, a.batch_size)
    out = []

    def row(part, fn, args, runs=1):
        fields = {"preset": preset, "task": task, "runs": runs, "part": part}
        fields.update(compute_dtype=dtype, conv_pack=pack, batch_size=a.batch_size)
        r = _timed_part("phaseparts", fields, fn, args, "ms_per_phase", 1, dtype)
        log("phaseparts", part, f"{r['ms_per_phase']:.3f} ms a phase of {runs} run(s)")
        out.append(r)
        return r

    def new_phase(st, k):
        return program.learn_phase(st, k)[:2]

    old_phase = _phase_latents_each_step(program)
    if parts:  # the minibatch is an argument (a closed-over one is a constant XLA may fold)
        row("phase", new_phase, (state, key))
        row("phase, latents each step (before)", old_phase, (state, key))

        steps = _PhaseSteps(program, key)
        after = jax.jit(steps.critic)(state.agent, batch)
        for each, what in ((False, ""), (True, ", latents each step (before)")):
            row(
                f"{a.updates_per_step} critic steps{what}",
                lambda s, b, each=each: steps.critic(s, b, each),
                (state.agent, batch),
            )
            row(
                f"{a.actor_updates} actor steps{what}",
                lambda s, b, each=each: steps.actor(s, b, each),
                (after, batch),
            )
            row(
                f"{c.model_updates_per_step} model steps{what}",
                lambda m, p, b, each=each: steps.model(m, p, b, each),
                (state.model, after.params, batch),
            )
    if runs_n > 1:
        many = jax.tree.map(lambda x: jnp.broadcast_to(x, (runs_n, *x.shape)), state)
        keys = jax.random.split(key, runs_n)
        for name, fn in (("phase", new_phase), ("phase, latents each step (before)", old_phase)):
            row(
                name,
                lambda st, ks, fn=fn: jax.lax.map(lambda x: fn(*x), (st, ks)),
                (many, keys),
                runs_n,
            )
    save()
    return out


PLAIN_CONVS = {"compute_dtype": "float32", "conv_pack": 1, "conv_s2d": False, "conv_form": "xla"}
AUTO_CONVS = {"compute_dtype": "auto", "conv_pack": "auto", "conv_s2d": "auto", "conv_form": "auto"}
XLA_FORM = {"conv_form": "xla"}
"""The learning convs as XLA's (AgentConfig.conv_form), as every run computed before the field."""
IN_STEPS = {"phase_inputs": "in_steps"}
"""A phase's targets and latents computed inside each step (AgentConfig.phase_inputs), as every
run computed before the field."""
TABLE_CELLS = (  # (preset, task, obs, timed T, timed episodes, agent/env overrides), cheap first
    ("authors", "reach", "state", 50, 2, {}),
    ("paper", "reach", "state", 50, 2, {}),
    ("authors", "grasp", "state", 50, 2, {}),
    ("paper", "grasp", "state", 50, 2, {}),
    ("fast", "reach", "state", 50, 2, {}),
    ("fast", "grasp", "state", 50, 2, {}),
    # 20 pixel replays of 100K frames are 42 GB (and map's outputs copy them): 25K each; a
    # replay's size does not change a step's cost (one slice write, one minibatch gather)
    ("authors", "reach", "pixels", 50, 2, {"replay_capacity": 25_000}),
    ("authors", "grasp", "pixels", 50, 2, {"replay_capacity": 25_000}),
    # learning every step: 10-step episodes time the same per-step cost in a fifth of the time
    ("fast", "reach", "pixels", 10, 1, {}),
    ("fast", "grasp", "pixels", 10, 1, {}),
    ("paper", "reach", "pixels", 10, 1, {"replay_capacity": 25_000}),
    ("paper", "grasp", "pixels", 10, 1, {"replay_capacity": 25_000}),
)


def table_cells(patterns: str = "*", warp: bool = False) -> list[tuple]:
    """TABLE_CELLS whose PRESET:TASK:OBS:IMPL matches one of the comma-separated fnmatch
    `patterns`: a pattern of three fields matches the table's own impls (jax, and warp for
    grasp with `warp`: grasp cells twice, once per device backend); grasp's impl 'mujoco' (its
    physics on the host, HOST_THREADS threads) only where a pattern's IMPL field names it
    (e.g. `*:grasp:pixels:mujoco`)."""
    overrides = {
        "jax": {},
        "warp": {"env.impl": "warp"},
        "mujoco": {"env.impl": "mujoco", "env.physics_threads": HOST_THREADS},
    }

    def matches(pattern: str, name: str, impl: str) -> bool:
        fields = pattern.split(":")
        if impl == "mujoco" and not (len(fields) == 4 and "mujoco" in fields[3]):
            return False  # the host's cells only where this pattern names them
        return fnmatch.fnmatch(name, pattern if len(fields) == 4 else pattern + ":*")

    cells = []
    for preset, task, obs, T, n, over in TABLE_CELLS:
        impls = ("jax", "warp") if warp and task == "grasp" else ("jax",)
        for impl in (*impls, "mujoco") if task == "grasp" else impls:
            name = f"{preset}:{task}:{obs}:{impl}"
            if any(matches(q, name, impl) for q in patterns.split(",")):
                cells.append((preset, task, obs, T, n, {**over, **overrides[impl]}))
    return cells


SETTING_RUNS = 20
"""A setting's runs: its 4 algos x 5 seeds (the paper's protocol)."""


def bench_table(
    cells,
    runs_n: int = SETTING_RUNS,
    convs: str = "auto",
    conv_form: str = "auto",
    phase_inputs: str = "auto",
) -> list[dict]:
    """Each cell as one mixed program of `runs_n` runs (a setting's 4 algos x 5 seeds: both actor
    rules, CMC on and off, by select) on the axis `auto` picks: seconds an episode of
    T steps, and `protocol_hours`, what the preset's protocol (its episodes of its episode length)
    costs at that rate: one row per cell of the README's preset table. `convs`: 'auto' (the
    runner's defaults: bf16 and packed by 2 on a GPU) or 'plain' (fp32, unpacked). `runs_n`
    beyond a setting's 20 is several settings in one program (both rewards: a sweep over
    env.reward and agent.algo); `hours_per_setting` is protocol_hours shared among them.
    `conv_form`: the learning convs' AgentConfig.conv_form for every cell ('auto' as the runner
    resolves it; with `auto` convs, 'xla' or 'pallas' for an A/B: the axis follows the form).
    `phase_inputs`: every cell's AgentConfig.phase_inputs, the same way ('in_steps' for an A/B)."""
    out = []
    every_cell = {"auto": AUTO_CONVS, "plain": PLAIN_CONVS}[convs]  # each cell's agent overrides
    if conv_form != "auto":
        every_cell = {**every_cell, "conv_form": conv_form}
    if phase_inputs != "auto":
        every_cell = {**every_cell, "phase_inputs": phase_inputs}
    for preset, task, obs, T, n, over in cells:
        cfg = C.preset(preset)
        row = (preset, task, {**every_cell, **over}, T, obs)
        for r in bench_train([row], (runs_n,), n, ("auto",), "auto", mixed=True):
            steps = cfg.train.episodes * cfg.env.episode_length
            r["protocol_episodes"] = cfg.train.episodes
            r["protocol_hours"] = r["s_per_episode"] / T * steps / 3600
            r["settings"] = runs_n / SETTING_RUNS
            r["hours_per_setting"] = r["protocol_hours"] / r["settings"]
            log(
                "table",
                preset,
                task,
                obs,
                over.get("env.impl", "jax"),
                r["seed_axis"],
                f"{r['s_per_episode']:.3f} s an episode of {T} steps,",
                f"{r['protocol_hours']:.2f} h for {cfg.train.episodes} episodes",
            )
            out.append(r)
        save()
    return out


def _replay_bytes(state) -> int:
    return sum(x.nbytes for x in jax.tree.leaves(state.replay))


def inline(out_path: str, **extra) -> None:
    """Start an inline run of sections (gpu_session.sh's phases call bench's functions from
    `python -c`): its JSON goes to out_path, with the machine under "machine" and `extra`'s keys
    (e.g. xla_flags) beside it, and the device's limits measured first (set_limits), so that
    every row gets its floor from this process."""
    global OUT_PATH
    OUT_PATH = out_path
    RESULT.update(machine=device_info(), **extra)
    set_limits()


def set_limits() -> tuple[float, str]:
    """Measure this device's matmul rates, bandwidth and launch latency into LIMITS (and the
    JSON), so that every row after carries its floor; returns the matmul rate MFU is reported
    against, and its name."""
    global LIMITS
    if jax.devices()[0].platform == "gpu":
        peak, peak_name = matmul_rate(8192, jnp.bfloat16), "bf16 8192^3 matmul"
        rates = {"bfloat16": peak, "float32": matmul_rate(8192, jnp.float32)}
        RESULT["matmul_tflops_measured"] = {"bf16": peak / 1e12, "fp32": rates["float32"] / 1e12}
        LIMITS = floors.machine_limits(rates, 256)
    else:
        peak, peak_name = matmul_rate(1024, jnp.float32), "fp32 1024^3 matmul"
        RESULT["matmul_tflops_measured"] = {"fp32": peak / 1e12}
        LIMITS = floors.machine_limits({"float32": peak}, 64)
    RESULT["limits"] = LIMITS
    log("limits", LIMITS)
    return peak, peak_name


def readings_rows(gpu: bool, pixels: bool) -> list[tuple]:
    """The `readings` section's bench_train calls, (rows, run counts, axes) each: what each
    reading of the method costs an episode, and a sweep of N runs against one run (issues 18,
    19). `readings`: both presets on state observations (1, 20 and, on a GPU, 80 runs, vmap; map
    at 20 for the A/B). `readingspixels` (a GPU's; a stride-1 84x84 phase takes minutes on the
    2-core CPU): the authors' per-episode learning on pixels, 1 and 5 runs with the preset's
    replay, 20 runs with a 25K replay each (20 x 100K frames is 42 GB, beyond what an H100
    holds beside the program; a replay's size does not change a step's cost), under map and
    vmap. Two sections, since together they overran a 480 s command (2026-12-24). The paper's
    pixel rows are in `train` (its episodes take minutes: T = 10 there)."""
    if pixels:
        if not gpu:
            raise SystemExit("readingspixels: the authors' pixel phases need a GPU")
        tasks = [("authors", "reach"), ("authors", "grasp")]
        small = [(p, t, {"replay_capacity": 25_000}) for p, t in tasks]
        return [(tasks, (1, 5), ("map", "vmap")), (small, (20,), ("map", "vmap"))]
    state = [(p, "reach", {}, 50, "state") for p in ("authors", "paper")]
    state += [("authors", "grasp", {}, 50, "state")]
    return [
        (state, (1, 20, 80) if gpu else (1, 20), ("vmap",)),
        ([("authors", "reach", {}, 50, "state")], (20,), ("map",)),
    ]


SECTIONS = (
    "updates",
    "planner",
    "train",
    "env",
    "physics",
    "breakdown",
    "pack",
    "readings",
    "readingspixels",
    "table",
    "stepparts",
    "phaseparts",
    "loops",
    "convlayers",
    "forms",
    "actforms",
    "profile",
)
"""bench's sections (--sections), each a branch of _run_sections."""


def main(argv=None):
    global OUT_PATH
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--suite", choices=("cpu", "gpu"), required=True)
    p.add_argument("--quick", action="store_true", help="fewer sizes and repeats")
    p.add_argument("--out", required=True)
    p.add_argument(
        "--sections",
        default="updates,planner,train,env",
        help="comma-separated, of: " + " ".join(SECTIONS),
    )
    p.add_argument(
        "--cells",
        default="*",
        help="table: comma-separated PRESET:TASK:OBS[:IMPL] patterns (fnmatch), e.g. "
        "'*:*:state,authors:*:pixels'; grasp runs on Warp too where warp-lang imports",
    )
    p.add_argument(
        "--convs",
        choices=("auto", "plain"),
        default="auto",
        help="table: the runner's conv defaults (auto: bf16, packed by 2 on a GPU) or plain "
        "fp32 unpacked convs (the README table's plain column)",
    )
    p.add_argument(
        "--conv-form",
        choices=("auto", "xla", "pallas"),
        default="auto",
        help="table: every cell's agent.conv_form (auto: as the runner resolves it; xla or "
        "pallas for an A/B of the learning convs' form, the seed axis following it)",
    )
    p.add_argument(
        "--phase-inputs",
        choices=("auto", "batched", "in_steps"),
        default="auto",
        help="table: every cell's agent.phase_inputs (auto: as the runner resolves it; in_steps "
        "for an A/B of a phase's targets and latents computed in each step)",
    )
    p.add_argument(
        "--forms",
        choices=tuple(FORMS),
        default="xla",
        help="every section's agents compute their autoencoder in this form of FORMS (the same "
        "network): e.g. --forms 'all im2col' --sections train",
    )
    a = p.parse_args(argv)
    OUT_PATH = a.out
    gpu = a.suite == "gpu"
    if gpu and jax.devices()[0].platform != "gpu":
        raise SystemExit("--suite gpu needs a GPU; jax sees " + str(jax.devices()))
    sections = a.sections.split(",")
    unknown = [x for x in sections if x not in SECTIONS]
    if unknown:  # before the limits' probes and minutes of earlier sections
        raise SystemExit(f"unknown section(s) {unknown}; the sections: {' '.join(SECTIONS)}")
    if "table" in sections and not table_cells(a.cells, warp=True):  # before minutes of rows
        names = ", ".join(":".join(c[:3]) for c in TABLE_CELLS)
        raise SystemExit(f"--cells {a.cells!r} matches no cell; the cells: {names}")
    RESULT.update({"suite": a.suite, "quick": a.quick, "machine": device_info()})
    RESULT["network_forms"] = a.forms
    log(RESULT["machine"])
    peak, peak_name = set_limits()
    save()
    with _network_forms(*FORMS[a.forms]):
        _run_sections(a, sections, gpu, peak, peak_name)
    log("wrote", a.out)


def _run_sections(a, sections, gpu, peak, peak_name) -> None:
    for section in sections:
        t_section = time.perf_counter()
        if section == "updates":
            if gpu or not a.quick:
                dtypes = ("float32", "bfloat16") if gpu else ("float32",)
                bench_updates(("fast", "paper"), peak, peak_name, True, dtypes, s2d=gpu)
            else:  # a fast update at batch 256 takes ~10 s on the 2-core CPU: batch 16 there
                bench_updates(("fast",), peak, peak_name, with_peer=False, batch_size=16)
        elif section == "breakdown":
            hlo = os.path.join(os.path.dirname(os.path.abspath(a.out)), "hlo") if gpu else None
            # On a CPU the paper-sized update takes seconds: the fast preset at batch 16 there.
            presets, b = (("fast", "paper"), 256) if gpu else (("fast",), 16)
            # Quick: on a GPU the 'repeat' decoder by depth-to-space and by upsampling first, on a
            # CPU 'repeat' and 'transpose' (as before the depth-to-space change, so that the CPU
            # quick suite keeps its time); the full suite has all three.
            if a.quick:
                ups = (MATERIALIZED, "repeat") if gpu else ("transpose", "repeat")
            else:
                ups = ("transpose", MATERIALIZED, "repeat")
            bench_breakdown(presets, ("float32", "bfloat16"), ups, b, hlo)
        elif section == "pack":  # agent.conv_pack on the stride-1 presets (batch 32 on a CPU)
            dtypes = ("float32", "bfloat16") if gpu else ("float32",)
            presets, b = ("authors", "paper"), 256 if gpu else 32
            bench_breakdown(presets, dtypes, ("repeat",), batch_size=b, packs=(1, 2, 4))
        elif section == "convlayers":  # the fast autoencoder's convs alone (batch 16 on a CPU)
            bench_convlayers(256 if gpu else 16, "bfloat16" if gpu else "float32")
        elif section == "forms":  # the fast autoencoder's conv forms (batch 16 on a CPU)
            bench_forms(batch_size=256 if gpu else 16, dtype="bfloat16" if gpu else "float32")
        elif section == "actforms":  # the acting step's encoder forms (issue 21's reach step)
            if gpu:
                bench_actforms(20, ("xla", "im2col", "pallas"), ("vmap",))
            else:  # llvmpipe's frames and a CPU's convs: 10 runs there
                bench_actforms(10, capacity=2000)
        elif section == "profile":  # the updates' device time per kernel (jax.profiler)
            bench_profile(256 if gpu else 16, calls=10 if gpu else 2)
        elif section == "planner":
            bench_planner((1, 5, 256))
        elif section == "loops":
            bench_loops("fast", 16 if not gpu else 256)
        elif section == "env":
            if gpu:
                sizes = (1, 16, 256, 1024)
                bench_env(sizes, sizes, steps=10 if a.quick else 20)
            else:
                bench_env((1, 16) if a.quick else (1, 16, 256), (1,) if a.quick else (1, 16), 10)
        elif section == "physics":
            # grasp's physics, JAX against MuJoCo Warp and its CUDA-graph modes (the cheaper
            # JAX solver settings that keep the scripted grasp's 32/32, 8 substeps and
            # ls_iterations 1, were timed on 2026-12-21 and not taken: grasp.py's table)
            batches = (1, 20, 80) if gpu else (1, 20)
            bench_physics(("jax",), batches, 10)
            # MuJoCo's C library on the host, its worlds on 1 and on HOST_THREADS host threads
            bench_physics(("mujoco",), batches, 10, ({}, {"physics_threads": HOST_THREADS}))
            bench_host_parts(batches, (1, HOST_THREADS), steps=10)  # its round trip, its host
            graphs = ({}, {"warp_phases": "unrolled"})
            if gpu:  # the staged graph modes run on a GPU only
                graphs += ({"warp_graph": "staged"}, {"warp_graph": "staged_ex"})
            bench_physics(("warp",), batches, 10, graphs)
        elif section == "readings":
            for rows, sizes, axes in readings_rows(gpu, pixels=False):
                bench_train(rows, sizes, 2, axes)
        elif section == "readingspixels":
            for rows, sizes, axes in readings_rows(gpu, pixels=True):
                bench_train(rows, sizes, 2, axes)
        elif section == "stepparts":  # issue 21's per-step path of one setting's 20 runs
            if gpu:
                bench_stepparts("authors", "reach", 20, 50, (1, 2, 4, 8))
                if importlib.util.find_spec("warp") is not None:  # grasp on Warp's physics
                    bench_stepparts("authors", "grasp", 20, 50, (1, 4), "warp", whole=not a.quick)
            else:  # llvmpipe draws a frame in ~5 ms on the 2-core CPU: 2 tiny runs there
                bench_stepparts("ci", "reach", 2, 5, (1, 2), whole=not a.quick)
        elif section == "phaseparts":  # the authors' learning phase of 20 runs (issue 21)
            if gpu:
                bench_phaseparts("authors", "reach", 20)
            else:  # the stride-1 84x84 phase at batch 256 takes minutes on the 2-core CPU
                bench_phaseparts("authors", "reach", 2, batch_size=16)
        elif section == "table":
            # Warp's CPU kernels are a debugging path (150x slower): its cells on a GPU only
            warp_ok = gpu and importlib.util.find_spec("warp") is not None
            cells = table_cells(a.cells, warp_ok)
            if not cells:  # only Warp cells were asked
                raise SystemExit(f"--cells {a.cells!r}: Warp cells need warp-lang on a GPU")
            bench_table(cells, convs=a.convs, conv_form=a.conv_form, phase_inputs=a.phase_inputs)
        elif section == "train":
            if gpu and a.quick:
                # The rows issue 8 asks for (1 and 5 seeds per preset, the sweep's cost, the
                # paper run's memory), most wanted first: a command cut short keeps the rows it
                # finished. The A/B rows of BENCHMARKS.md's before/after table (bf16, transposed
                # decoder) are in the full suite: each row compiles for 15-25 s on an H100, and
                # the quick suite has to fit one 10-minute device command.
                bench_train([("fast", "reach")], (1, 5), 2, axes=("map", "vmap"))
                bench_train([("paper", "reach", {}, 10), ("fast", "grasp")], (5,), 2, ("map",))
                # The 1-seed rows of the other two, for their sweep ratio (no GPU run had them).
                bench_train([("paper", "reach", {}, 10), ("fast", "grasp")], (1,), 2, ("map",))
            elif not gpu and a.quick:
                # The CPU's quick rows: a pixel sweep's cost (ci, map: what auto picks there)
                # and the authors reading on state vectors, the CPU's own track.
                bench_train([("ci", "reach")], (1, 5), 2, axes=("map",))
                bench_train([("authors", "reach", {}, 50, "state")], (1, 20), 2, ("vmap", "map"))
            else:
                # On a CPU the fast preset's pixel episodes take minutes each: ci only there.
                todo = [("ci", "reach"), ("ci", "grasp")]
                todo += [("fast", "reach"), ("fast", "grasp"), ("paper", "reach")] if gpu else []
                bench_train(todo, (1, 5), episodes=3, axes=("vmap", "map"))
                if gpu:  # the before/after rows of BENCHMARKS.md
                    bf16 = {"compute_dtype": "bfloat16"}
                    ab = [
                        ("fast", "reach", bf16),
                        ("fast", "reach", {"decoder_upsample": "transpose"}),
                    ]
                    ab += [("fast", "grasp", bf16), ("paper", "reach", bf16)]
                    bench_train(ab, (5,), episodes=3, axes=("map",))
        else:
            raise SystemExit(f"unknown section {section!r}")
        RESULT.setdefault("section_s", {})[section] = time.perf_counter() - t_section
        save()


if __name__ == "__main__":
    main()
