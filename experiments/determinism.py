"""Is the same run the same run twice? `python -m experiments.determinism --preset paper --task
grasp --episodes 20`.

One program of COPIES copies of the same runs: CACLA without CMC at several values of
alpha_plan, a field it never reads, so every copy starts from the same keys and computes the
same thing. On the CPU the copies are the same rows (tests/test_sensitivity.py); a device whose
float sums run in an order that varies (atomics in scatters, in MuJoCo Warp's contact kernels,
some cuDNN algorithms) gives rows that part, and a chaotic run turns a last-bit difference into
another run. Reports, per seed, the first episode where any copy's row differs from the first
copy's (none: identical), the copies' spread of success over the last 10% of episodes, and the
seconds an episode took; with the XLA flags it ran under, so that one process per flag setting
(`XLA_FLAGS=--xla_gpu_deterministic_ops=true`) says what determinism costs.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile

import numpy as np

from cmc_jax import config as C
from cmc_jax import plotting, runner, tasks
from experiments import sensitivity as S

COPIES = (0.1, 1.0, 10.0, 100.0)
"""alpha_plan of each copy: values CACLA never reads (its planner never acts)."""
COMPARED = ("env_steps", "return_ext", "success", "critic_loss", "actor_loss")


def first_difference(a: list[dict], b: list[dict], seed: int) -> int | None:
    """The first episode at which seed `seed`'s row in `b` differs from `a`'s (None: never)."""
    for ra, rb in zip(a, b, strict=True):
        if int(ra["seed"]) != seed:
            continue
        if any(ra[k] != rb[k] for k in COMPARED):
            return int(ra["episode"])
    return None


def measure(cfg: C.Config, out: str, copies=COPIES) -> dict:
    """Run the copies as one program into `out`; the report (JSON-ready)."""
    cfg = C.with_algo(cfg, "cacla")
    runner.run(
        cfg,
        out,
        overwrite=True,
        progress=False,
        plot=False,
        checkpoint=False,
        sweep={"cmc.plan_lr": tuple(copies)},
    )
    dirs = [os.path.join(out, f"plan_lr={v:g}") for v in copies]
    rows = [plotting.read_rows(d) for d in dirs]
    success = np.stack([S.tail_stats(d)["success"] for d in dirs])  # [copies, seeds]
    # wall_s is stamped once a chunk: time the chunks after the first (it holds the compile).
    ends = {int(r["episode"]): float(r["wall_s"]) for r in rows[0]}
    episodes = max(ends)
    first = max(e for e, w in ends.items() if w == min(ends.values()))
    per_episode = (ends[episodes] - ends[first]) / (episodes - first) if episodes > first else None
    seeds = []
    for i in range(cfg.train.seeds):
        firsts = [first_difference(rows[0], r, i) for r in rows[1:]]
        parted = [f for f in firsts if f is not None]
        seeds.append(
            {
                "seed": cfg.train.seed + i,
                "first_difference": min(parted) if parted else None,
                "success_min": float(success[:, i].min()),
                "success_max": float(success[:, i].max()),
            }
        )
    return {
        "task": cfg.env.task,
        "impl": cfg.env.impl,
        "episodes": episodes,
        "copies": len(copies),
        "runs": len(copies) * cfg.train.seeds,
        "s_per_episode": per_episode,  # None: one chunk only
        "identical": all(s["first_difference"] is None for s in seeds),
        "seeds": seeds,
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
        "device": plotting.run_device(dirs[0]),
    }


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--preset", choices=tuple(S.VALUES), default="paper")
    p.add_argument("--task", choices=tasks.names(), default="grasp")
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--impl", choices=C.choices(C.EnvConfig, "impl"), default="jax")
    p.add_argument("--out", default=None, help="JSON to write (default: print only)")
    args = p.parse_args(argv)
    cfg = S.base_config(args.preset, args.task, args.episodes, impl=args.impl)
    chunk = max(1, args.episodes // 4)  # four chunks: the last three time an episode
    cfg = C.replace(cfg, train={"seeds": args.seeds, "episodes_per_chunk": chunk})
    with tempfile.TemporaryDirectory() as tmp:
        result = measure(cfg, tmp)
    text = json.dumps(result, indent=1)
    print(text)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text + "\n")


if __name__ == "__main__":
    main()
