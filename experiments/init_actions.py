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
ROLLOUTS = 20
"""Episodes of the untrained actor with noise, per run."""
AUTHORS_NOISE = 20.0
"""The authors' exploration noise in degrees (std 1 of the 20-degree box: config.authors)."""


def initial_actions(cfg: C.Config, seed: int, num_seeds: int) -> np.ndarray:
    """[num_seeds, RESETS, action_size]: the untrained actor's actions (no noise, no planner) of
    runs 0..num_seeds-1 of base seed `seed`, on RESETS reset observations (key 7)."""
    program = train.make_program(cfg)
    reset, _ = train.env_fns(program.env)
    name = "state" if cfg.env.obs == "state" else "pixels/view_0"
    state = runs.init_seeds(program, seed, num_seeds)

    @jax.jit  # one program: op by op, the resets and both networks took twice as long (2-core CPU)
    def actions(params, keys):
        obs = jax.vmap(reset)(keys).obs[name]
        return jax.vmap(lambda p: program.agent.act(p, program.agent.encode_act(p, obs)))(params)

    keys = jax.random.split(jax.random.PRNGKey(7), RESETS)
    return np.asarray(actions(state.agent.params, keys))


def untrained_rows(
    cfg: C.Config, seed: int, num_seeds: int, episodes: int, noise_std: float
) -> list[dict[str, np.ndarray]]:
    """Each episode's metrics [num_seeds] of runs 0..num_seeds-1 of base seed `seed` acting with
    their untrained actors (no update, no planner) and exploration noise of std `noise_std`
    degrees, from the keys their training starts from: what such a run's first episodes find."""
    cfg = C.replace(
        C.with_algo(cfg, "cacla"),
        agent={"updates_per_step": 0, "noise_std": noise_std},
        train={"seeds": num_seeds},
    )
    program = train.make_program(cfg)
    state = runs.init_seeds(program, seed, num_seeds)
    episode = runs.episode_fn(program, 1, "vmap")
    rows = []
    for _ in range(episodes):
        state, m = episode(state)
        rows.append({k: np.asarray(v) for k, v in m.items()})
    return rows


def untrained_success(
    cfg: C.Config, seed: int, num_seeds: int, episodes: int, noise_std: float
) -> np.ndarray:
    """[num_seeds]: the success rate over `episodes` episodes of `untrained_rows`."""
    rows = untrained_rows(cfg, seed, num_seeds, episodes, noise_std)
    return np.mean([r["success"] for r in rows], axis=0)


def _tail(d: str) -> np.ndarray | None:
    return S.tail_stats(d)["success"] if os.path.isdir(d) else None


def report(root: str, preset: str, task: str, results: str) -> str | None:
    """results/init_actions_<preset>_<task>.md for a one-program study (None: there is none)."""
    one = os.path.join(S.study_dir(root, preset, task), S.ONE)
    if not S._has_sweep(one):
        return None
    study = runner.load_config(os.path.join(one, "config.json"))
    # The actor's init does not depend on the physics; the rollouts run MJX's JAX physics.
    cfg = C.replace(study, env={"impl": "jax"})
    alpha = S.pick(one)
    step = cfg.env.max_step_deg
    noises = (cfg.agent.noise_std, AUTHORS_NOISE)
    episodes = S.tail_stats(S.one_point(one, S.FRESH_SEED, "cacla", alpha))["episodes"]
    grasp = task == "grasp"
    impl = study.env.impl
    physics = f"{S.PHYSICS[impl]}; the rollouts here MJX's JAX physics" if impl in S.PHYSICS else ""
    lines = [
        f"### The initial actor, run by run: `{preset}` preset, sparse {task}, state observations",
        "",
        f"Each run's actor before it learns (the keys its training starts from): its mean action "
        f"over {RESETS} resets, no noise and no planner"
        + (
            " (the shoulder's step in degrees, the share of resets where the hand closes)"
            if grasp
            else ""
        )
        + f"; the success it finds over {ROLLOUTS} episodes acting with exploration noise but no "
        f"update or planner, at this preset's std {noises[0]:g} degrees "
        f"({noises[0] / step:.3f} of the box) and at the authors' {noises[1]:g} (1 of the box); "
        f"then the run's own success in the study, over the last 10% of its {episodes} episodes "
        f"(CACLA: the mean over its {len(S.sweep_values(one))} copies, one per alpha)."
        + (f" The study ran on {physics}." if physics else ""),
        "",
        f"| run | {'shoulder step (deg) | hand closes' if grasp else 'mean action'} | "
        f"untrained, {noises[0]:g} deg | untrained, {noises[1]:g} deg | CACLA | "
        f"CACLA+CMC at {alpha:g} |",
        "|---|---|---|---|---|---|" + ("---|" if grasp else ""),
    ]
    for base in (S.TUNING_SEED, S.FRESH_SEED):
        acts = initial_actions(cfg, base, S.SEEDS)
        found = [untrained_success(cfg, base, S.SEEDS, ROLLOUTS, n) for n in noises]
        cacla = np.stack(
            [_tail(S.one_point(one, base, "cacla", v)) for v in S.sweep_values(one)]
        ).mean(0)
        cmc = _tail(S.one_point(one, base, "cacla+cmc", alpha))
        for i in range(S.SEEDS):
            a = acts[i]
            act = (
                f"{a[:, 0].mean() * step:+.1f} | {(a[:, 1] > 0).mean():.2f}"
                if grasp
                else " ".join(f"{x:+.2f}" for x in a.mean(0))
            )
            lines.append(
                f"| {base + i} | {act} | {found[0][i]:.2f} | {found[1][i]:.2f} | "
                f"{cacla[i]:.2f} | {cmc[i]:.2f} |"
            )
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
