"""What each run's actor does before it learns, beside what the run reached: `python -m
experiments.init_actions --preset paper --task grasp`.

A sensitivity study's runs start from the keys of their seeds (runs.init_seeds, as training
does). Where the exploration noise is small against the action box (the paper preset: std 1
degree of a 20-degree step, 0.05 of the box), a run's first episodes are its initial actor's
actions, and on a sparse task a run whose actor never reaches a reward learns nothing from it.
This writes results/init_actions_<preset>_<task>.md: per run of the study's two seed blocks, the
initial actor's mean action over 256 resets (on grasp: the shoulder's step in degrees and the
share of resets where the hand closes), next to CACLA's and CACLA+CMC's tail success there.
"""

from __future__ import annotations

import argparse
import os

import jax
import numpy as np

from cmc_jax import config as C
from cmc_jax import runner, runs, train
from experiments import sensitivity as S

RESETS = 256


def initial_actions(cfg: C.Config, seed: int, num_seeds: int) -> np.ndarray:
    """[num_seeds, RESETS, action_size]: the untrained actor's actions (no noise, no planner) of
    runs 0..num_seeds-1 of base seed `seed`, on RESETS reset observations (key 7)."""
    program = train.make_program(cfg)
    reset, _ = train.env_fns(program.env)
    obs = jax.vmap(reset)(jax.random.split(jax.random.PRNGKey(7), RESETS)).obs
    obs = obs["state" if cfg.env.obs == "state" else "pixels/view_0"]
    state = runs.init_seeds(program, seed, num_seeds)

    def act(params):
        phi = program.agent.encode(params, obs)
        return program.agent.act(params, phi)

    return np.asarray(jax.vmap(act)(state.agent.params))


def _tail(d: str) -> np.ndarray | None:
    return S.tail_stats(d)["success"] if os.path.isdir(d) else None


def report(root: str, preset: str, task: str, results: str) -> str | None:
    """results/init_actions_<preset>_<task>.md for a one-program study (None: there is none)."""
    one = os.path.join(S.study_dir(root, preset, task), S.ONE)
    if not S._has_sweep(one):
        return None
    cfg = runner.load_config(os.path.join(one, "config.json"))
    cfg = C.replace(cfg, env={"impl": "jax"})  # the actor's init does not depend on the physics
    alpha = S.pick(one)
    step = cfg.env.max_step_deg
    lines = [
        f"### The initial actor, run by run: `{preset}` preset, sparse {task}, state observations",
        "",
        f"The actor of each run before it learns (the keys its training starts from), mean over "
        f"{RESETS} resets, no noise and no planner; then the run's success over the last 10% of "
        f"its {S.tail_stats(S.one_point(one, S.FRESH_SEED, 'cacla', alpha))['episodes']} "
        f"episodes (CACLA: mean over its {len(S.sweep_values(one))} copies, one per alpha). "
        f"Exploration noise: std {cfg.agent.noise_std:g} degrees, {cfg.agent.noise_std / step:.3f} "
        "of the box.",
        "",
    ]
    grasp = task == "grasp"
    head = (
        "| run | shoulder step (deg) | hand closes | CACLA success | CACLA+CMC at the pick |"
        if grasp
        else "| run | mean action | CACLA success | CACLA+CMC at the pick |"
    )
    lines += [head, "|---|---|---|---|---|" if grasp else "|---|---|---|---|"]
    for base in (S.TUNING_SEED, S.FRESH_SEED):
        acts = initial_actions(cfg, base, S.SEEDS)
        cacla = np.stack(
            [_tail(S.one_point(one, base, "cacla", v)) for v in S.sweep_values(one)]
        ).mean(0)
        cmc = _tail(S.one_point(one, base, "cacla+cmc", alpha))
        for i in range(S.SEEDS):
            a = acts[i]
            first = (
                f"{a[:, 0].mean() * step:+.1f} | {(a[:, 1] > 0).mean():.2f}"
                if grasp
                else " ".join(f"{x:+.2f}" for x in a.mean(0))
            )
            lines.append(f"| {base + i} | {first} | {cacla[i]:.2f} | {cmc[i]:.2f} |")
    md = "\n".join(lines) + "\n"
    with open(os.path.join(results, f"init_actions_{preset}_{task}.md"), "w") as f:
        f.write(md)
    return md


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--preset", choices=tuple(S.VALUES), required=True)
    p.add_argument("--task", choices=("reach", "grasp"), required=True)
    p.add_argument("--root", default="results/sensitivity")
    p.add_argument("--results", default="results")
    args = p.parse_args(argv)
    md = report(args.root, args.preset, args.task, args.results)
    if md is None:
        raise SystemExit(f"no one-program study of {args.preset} {args.task} under {args.root}")
    print(md)


if __name__ == "__main__":
    main()
