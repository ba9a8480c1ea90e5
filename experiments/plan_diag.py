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

from cmc_jax import config as C
from cmc_jax import runner
from cmc_jax.cmc import planner


def planner_vs_actor(out: str, states: int = 2000) -> list[dict]:
    """One dict per seed: episode of the checkpoint, and per dimension abs_shift, shift, flips."""
    with open(os.path.join(out, "config.json")) as f:
        cfg = runner.config_from_dict(json.load(f))
    if not cfg.cmc.enabled:
        raise SystemExit(f"{out}: {C.algo_name(cfg)} has no planner")
    program, state, episode = runner.restore_latest(cfg, out, "diagnose the planner of")
    plan = planner.make_planner(cfg.cmc, program.latent_model, program.action_scale)

    @jax.jit
    def plan_and_act(agent_params, model_params, frames):
        phi = program.agent.encode(agent_params, frames)
        act = lambda q: program.agent.act(agent_params, q[None])[0]  # noqa: E731
        planned = jax.vmap(lambda f: plan(model_params, act, f)[0])(phi)
        return planned, program.agent.act(agent_params, phi)

    rows = []
    for seed in range(cfg.train.seeds):
        s = jax.tree.map(lambda x, seed=seed: x[seed], state)
        n, cap = int(s.replay.count), s.replay.frames.shape[0]
        idx = np.arange(max(0, n - states), n) % cap
        planned, actor = map(
            np.asarray, plan_and_act(s.agent.params, s.model.params, s.replay.frames[idx])
        )
        d = planned - actor
        rows.append(
            {
                "seed": seed,
                "checkpoint_episode": episode,
                "states": len(idx),
                "abs_shift": np.abs(d).mean(0).tolist(),
                "shift": d.mean(0).tolist(),
                "sign_flips": (np.sign(planned) != np.sign(actor)).mean(0).tolist(),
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
