"""How far the CMC planner's action departs from the actor's, per action dimension, measured on
the latest states of each seed's replay from a run's latest checkpoint.

    python -m experiments.plan_diag RUN_DIR [RUN_DIR ...] [--states 2000]

Per seed and action dimension: mean |a_plan - mu(phi)|, the mean signed shift (equal to the mean
|shift| in magnitude when the planner pushes one way: a bias, not noise) and the fraction of
states where the plan has the other sign than the actor (for grasp's action[1], whether the hand
opens instead of closing). The plan is Algorithm 1's (H, K, alpha_plan, R* from the run's config)
without exploration noise. Used for results/REPRODUCTION.md's sparse-grasp ablation.
"""

from __future__ import annotations

import argparse
import json
import os

import jax
import numpy as np

from cmc_jax import runner, train
from cmc_jax.checkpoint import Checkpointer
from cmc_jax.cmc import planner


def planner_vs_actor(out: str, states: int = 2000) -> list[dict]:
    """One dict per seed: episode of the checkpoint, and per dimension abs_shift, shift, flips."""
    with open(os.path.join(out, "config.json")) as f:
        cfg = runner.config_from_dict(json.load(f))
    if not cfg.agent.uses_cmc:
        raise SystemExit(f"{out}: {cfg.agent.algo} has no planner")
    program = train.make_program(cfg)
    ckpt = Checkpointer(os.path.join(out, "checkpoints"))
    latest = ckpt.latest()
    if latest is None:
        raise SystemExit(f"no checkpoint in {out!r}")
    state = ckpt.restore(latest, program.init_seeds(cfg.train.seed, cfg.train.seeds))
    ckpt.close()
    c = cfg.cmc
    rows = []
    for seed in range(cfg.train.seeds):
        s = jax.tree.map(lambda x, seed=seed: x[seed], state)
        n, cap = int(s.replay.count), s.replay.frames.shape[0]
        idx = np.arange(max(0, n - states), n) % cap
        params = s.agent.params
        phi = program.agent.encode(params, s.replay.frames[idx])
        actor = np.asarray(program.agent.act(params, phi))

        def plan_one(f, params=params, s=s):
            act = lambda q: program.agent.act(params, q[None])[0]  # noqa: E731
            return planner.plan(
                program.latent_model,
                s.model.params,
                act,
                f,
                horizon=c.horizon,
                iters=c.plan_iters,
                lr=c.plan_lr,
                r_star=c.r_star,
            )[0]

        plan = np.asarray(jax.jit(jax.vmap(plan_one))(phi))
        d = plan - actor
        rows.append(
            {
                "seed": seed,
                "checkpoint_episode": int(latest),
                "states": len(idx),
                "abs_shift": np.abs(d).mean(0).tolist(),
                "shift": d.mean(0).tolist(),
                "sign_flips": (np.sign(plan) != np.sign(actor)).mean(0).tolist(),
            }
        )
    return rows


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("runs", nargs="+")
    p.add_argument("--states", type=int, default=2000, help="latest replay states per seed")
    a = p.parse_args(argv)
    for out in a.runs:
        for r in planner_vs_actor(out, a.states):
            fmt = lambda v: "[" + ", ".join(f"{x:+.3f}" for x in v) + "]"  # noqa: E731
            print(
                f"{out} seed {r['seed']} (episode {r['checkpoint_episode']}, {r['states']} states):"
                f" |shift| {fmt(r['abs_shift'])} shift {fmt(r['shift'])}"
                f" sign flips {fmt(r['sign_flips'])}"
            )


if __name__ == "__main__":
    main()
