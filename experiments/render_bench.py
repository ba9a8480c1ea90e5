"""Render timing: ms per frame of `Renderer.render_batch`, frame by frame against tiled.

    python -m experiments.render_bench --out FILE.json [--batches 1 16 64 256] [--repeats 5]

For each env (reach and grasp, both drawn at --size x --size from their own camera; the grasp env
itself renders 32 x 64) and each draw mode of `cmc_jax.envs.render` ("frame", "tiled", "viewport";
a batch of one is always drawn frame by frame), times `render_batch` on random poses: one warm-up
call, then the median of --repeats calls. The same poses go to every mode, and the JSON records,
per env and batch, how far each mode's frames are from the frame-by-frame ones (the rounding that
separates "viewport" from "frame" depends on the GPU and driver). The GL vendor and renderer
strings say which device drew.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import statistics
import sys
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from cmc_jax import envs  # noqa: E402
from cmc_jax.envs import grasp, reach, render  # noqa: E402

CAMERAS = {"reach": reach.CAMERA, "grasp": grasp.CAMERA}


def log(*a):
    print(*a, file=sys.stderr, flush=True)


def random_poses(model: mujoco.MjModel, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Hinges uniform in their range (else +-pi/2), free bodies nudged, mocap bodies moved."""
    rng = np.random.default_rng(seed)
    qpos = np.tile(model.qpos0, (n, 1))
    for j in range(model.njnt):
        adr = model.jnt_qposadr[j]
        if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE:
            lo, hi = model.jnt_range[j] if model.jnt_limited[j] else (-np.pi / 2, np.pi / 2)
            qpos[:, adr] = rng.uniform(lo, hi, n)
        elif model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE:
            qpos[:, adr : adr + 2] += rng.uniform(-0.05, 0.05, (n, 2))
    mocap = np.zeros((n, model.nmocap, 3))
    for body in np.flatnonzero(model.body_mocapid >= 0):
        shift = np.c_[rng.uniform(-0.25, 0.25, (n, 2)), np.zeros(n)]
        mocap[:, model.body_mocapid[body]] = model.body_pos[body] + shift
    return qpos, mocap


def gl_strings() -> dict[str, str]:
    """GL vendor, renderer and version, asked on the render thread from a throwaway context."""

    def ask():
        from OpenGL import GL

        ctx = mujoco.GLContext(1, 1)
        ctx.make_current()
        try:
            names = ("vendor", "renderer", "version")
            return {k: GL.glGetString(getattr(GL, f"GL_{k.upper()}")).decode() for k in names}
        finally:
            ctx.free()

    return render._RENDER_THREAD.submit(ask).result()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True, help="JSON file to write")
    ap.add_argument("--envs", nargs="+", default=["reach", "grasp"], choices=sorted(CAMERAS))
    ap.add_argument("--modes", nargs="+", default=["frame", "tiled", "viewport"])
    ap.add_argument("--batches", nargs="+", type=int, default=[1, 16, 64, 256])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--size", type=int, default=84, help="image height and width")
    args = ap.parse_args()
    t_start = time.perf_counter()

    result: dict = {
        "when": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "host": platform.node(),
        "cpu_count": os.cpu_count(),
        "mujoco": mujoco.__version__,
        "image": [args.size, args.size],
        "repeats": args.repeats,
        "max_atlas_side": render.MAX_ATLAS_SIDE,
        "timings": [],
        "vs_frame": [],
    }
    for name in args.envs:
        env = envs.make(name, pixels=False)
        r = render.Renderer(env.mj_model, args.size, args.size, camera=CAMERAS[name])
        result.setdefault("gl", gl_strings())
        for batch in args.batches:
            q, m = random_poses(env.mj_model, batch, seed=batch)
            frames = {}
            for mode in args.modes:
                r.draw = mode
                frames[mode] = r.render_batch(q, m)  # warm-up: contexts, atlas size
                times = []
                for _ in range(args.repeats):
                    t = time.perf_counter()
                    r.render_batch(q, m)
                    times.append(time.perf_counter() - t)
                ms = 1e3 * statistics.median(times)
                row = {"env": name, "draw": mode, "batch": batch, "ms_per_call": round(ms, 3)}
                row["ms_per_frame"] = round(ms / batch, 4)
                result["timings"].append(row)
                log(f"{name:6s} {mode:9s} batch {batch:4d}: {ms / batch:8.3f} ms/frame")
            for mode in [d for d in args.modes if d != "frame" and "frame" in frames]:
                diff = np.abs(frames[mode].astype(np.int16) - frames["frame"]).max(-1)
                result["vs_frame"].append(
                    {
                        "env": name,
                        "draw": mode,
                        "batch": batch,
                        "equal": bool(not diff.any()),
                        "max_abs_diff": int(diff.max()),
                        "pixels_differ": int((diff > 0).sum()),
                        "pixels": int(diff.size),
                    }
                )
    result["wall_s"] = round(time.perf_counter() - t_start, 1)
    log(json.dumps(result["gl"]), f"{result['wall_s']} s")
    for row in result["vs_frame"]:
        log(row)
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(result, f, indent=1)


if __name__ == "__main__":
    main()
