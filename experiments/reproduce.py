"""Reproduce the paper's experiments: `python -m experiments.reproduce --figure 5 --budget short`.

Runs the sweeps a figure needs (a setting's four algos x 5 seeds as ONE program; `--together`: a
task's settings, both rewards, as one program of 40 runs), resuming any run
already in `--root` (so a budget that does not fit one 10-minute GPU command continues in the
next), then writes `results/figN.png` and updates `results/REPRODUCTION.md` with a table of the
paper's value against ours for every claim of that figure.

Figures: 5 (reach, dense and sparse), 8 (grasp, dense and sparse), 9 (the latent model's error in
the sparse settings, from the CMC runs of 5 and 8), 10 (CACLA+CMC on sparse grasp for H = 1..5).
Budgets: smoke (ci preset, a few episodes, CPU minutes), short (fast preset, the episodes that fit
one device run per setting), full (the paper preset and protocol: 10K episodes x 5 seeds), state
and pixels (the authors preset, 10K episodes x 5 seeds, on state vectors or pixels).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import signal
import subprocess
import sys

import numpy as np

from cmc_jax import config as C
from cmc_jax import plotting, runner
from experiments import stats

BUDGETS = {
    # preset, episodes, seeds, observations (None: the preset's). `short` is bounded by time
    # rather than episodes: on the GPU each run gets --time-limit seconds of one device command
    # and stops there (the table says how many episodes that was); 2000 is only the cap.
    "smoke": ("ci", 6, 2, None),
    "short": ("fast", 2000, 5, None),
    "full": ("paper", 10_000, 5, None),
    # The paper's protocol (10K episodes, 5 seeds) under the authors' code's schedule (learning
    # once per episode): on the tasks' state vectors (the CPU track: a reach setting's 20 runs
    # take ~20 min of the 2-core CPU, a grasp one hours), and from pixels (the GPU track).
    "state": ("authors", 10_000, 5, "state"),
    "pixels": ("authors", 10_000, 5, "pixels"),
}

# The paper's claims (Sec. V): (figure, task, reward, algo) -> (what the paper reports, a check
# of our final reward that says whether we see the same thing, in words).
CLAIMS = [
    ("5", "reach", "dense", "ddpg", "converges to about -10"),
    ("5", "reach", "dense", "cacla", "converges to about -4"),
    ("5", "reach", "dense", "ddpg+cmc", "near-optimal"),
    ("5", "reach", "dense", "cacla+cmc", "near-optimal, peak in < 4K episodes"),
    ("5", "reach", "sparse", "ddpg", "no improvement"),
    ("5", "reach", "sparse", "cacla", "below 0.5"),
    ("5", "reach", "sparse", "ddpg+cmc", "0.69"),
    ("5", "reach", "sparse", "cacla+cmc", "0.94"),
    ("8", "grasp", "dense", "ddpg", "below 0.5 by 5K episodes"),
    ("8", "grasp", "dense", "cacla", "below 0.5 by 5K episodes"),
    ("8", "grasp", "dense", "ddpg+cmc", "below 0.5 by 5K episodes"),
    ("8", "grasp", "dense", "cacla+cmc", "0.5 in < 5K episodes"),
    ("8", "grasp", "sparse", "ddpg", "no improvement"),
    ("8", "grasp", "sparse", "cacla", "below 0"),
    ("8", "grasp", "sparse", "ddpg+cmc", "0.22"),
    ("8", "grasp", "sparse", "cacla+cmc", "0.81"),
]

SETTINGS = {
    "5": [("reach", "dense"), ("reach", "sparse")],
    "8": [("grasp", "dense"), ("grasp", "sparse")],
    "9": [("reach", "sparse"), ("grasp", "sparse")],
    "10": [("grasp", "sparse")],
}
HORIZONS = (1, 2, 3, 4, 5)


def run_dir(
    root: str,
    budget: str,
    task: str,
    reward: str,
    algo: str,
    horizon: int = 3,
    together: bool | None = None,
) -> str:
    """Where a figure's run lives: root/budget/TASK_REWARD/ALGO, in its setting's program, or,
    `together` (--together), root/budget/TASK/REWARD/ALGO: the points of the task's program, a
    sweep over env.reward and agent.algo. None (the readers'): the first layout that holds the
    run (a setting's program, then its task's), else the setting's."""
    name = algo if horizon == 3 else f"{algo}_H{horizon}"
    apart = os.path.join(root, budget, f"{task}_{reward}", name)
    joint = os.path.join(root, budget, task, reward, name)
    if together is None:
        together = not _has_run(apart) and _has_run(joint)
    return joint if together else apart


def _config(budget, task, reward, algo, horizon=3, episodes=None) -> C.Config:
    preset, eps, seeds, obs = BUDGETS[budget]
    base = C.preset(preset)
    if obs is not None:
        base = C.replace(base, env={"obs": obs})
    agent = {}
    if budget == "short":
        # A run of ~20-50 episodes cannot spend 10 of them warming up (fast's 500 transitions
        # were half of the first GPU runs, results/REPRODUCTION.md): one minibatch is enough
        # to start from.
        agent["warmup_steps"] = base.agent.batch_size
    # Small chunks: a time-limited run stops at a chunk boundary, so a chunk bounds the overrun.
    chunk = 5 if budget == "short" else base.train.episodes_per_chunk
    cfg = C.replace(
        base,
        env={"task": task, "reward": reward},
        agent=agent,
        cmc={"horizon": horizon},
        train={"episodes": episodes or eps, "seeds": seeds, "episodes_per_chunk": chunk},
    )
    return C.with_algo(cfg, algo)


def _has_run(d: str) -> bool:
    return plotting.metrics_path(d) is not None


def _no_runs(ax, what: str) -> None:
    ax.text(
        0.5,
        0.5,
        f"{what}:\nnot run at this budget",
        ha="center",
        va="center",
        transform=ax.transAxes,
    )
    ax.set_axis_off()


def _run(cfg, out, progress, time_limit, checkpoint=True) -> None:
    runner.run(
        cfg,
        out,
        resume=_has_run(out),
        progress=progress,
        plot=False,
        time_limit_s=time_limit,
        checkpoint=checkpoint,
    )


def _programs(todo, together: bool = False):
    """(program directory, its first config, its sweep) of the runs, in order: a setting's algos
    as one sweep over agent.algo in the setting's directory, or, `together`, a task's settings as
    one sweep over env.reward and agent.algo in the task's. The sweep's points' directories are
    exactly the runs' (run_dir), and its grid is every reward with every algo (the filters of
    selected_jobs pick rewards and algos apart)."""
    groups: dict[str, tuple[C.Config, dict[str, list[str]]]] = {}
    for cfg, out in todo:
        d = os.path.dirname(os.path.dirname(out) if together else out)
        values = groups.setdefault(d, (cfg, {"env.reward": [], "agent.algo": []}))[1]
        for field, v in (("env.reward", cfg.env.reward), ("agent.algo", C.algo_name(cfg))):
            if v not in values[field]:
                values[field].append(v)
    return [
        (d, cfg, {f: tuple(v) for f, v in values.items() if together or f == "agent.algo"})
        for d, (cfg, values) in groups.items()
    ]


def _run_sweep(cfg, program_dir, sweep, time_limit, checkpoint=True) -> None:
    """A program's runs (its sweep's points x seeds) as ONE program (runner.run's sweep over
    agent.algo, the shortcut, and for --together env.reward: its points' directories are the
    runs', run_dir's)."""
    runner.run(
        cfg,
        program_dir,
        resume=os.path.exists(os.path.join(program_dir, "sweep.json")),
        progress=True,
        plot=False,
        time_limit_s=time_limit,
        checkpoint=checkpoint,
        sweep=sweep,
    )


def _run_parallel(todo, time_limit: float | None, checkpoint: bool = True) -> None:
    """Each run in its own process on the same device, so that all runs of a setting share one
    time-limited device command. On an H100 this does not add throughput for `fast` pixel runs
    (one already keeps the card busy; four side by side each ran at ~1/4 of the speed). Each
    process allocates GPU memory as it needs it."""
    env = {**os.environ, "XLA_PYTHON_CLIENT_PREALLOCATE": "false"}
    procs = []
    for cfg, out in todo:
        os.makedirs(os.path.dirname(out), exist_ok=True)
        args = [sys.executable, "-m", "experiments.reproduce", "--single", out]
        if time_limit:
            args += ["--time-limit", str(time_limit)]
        if not checkpoint:
            args += ["--no-checkpoint"]
        # Beside the run's directory: a run refuses a non-empty directory it did not make.
        with open(out + ".request.json", "w") as f:
            json.dump(runner.config_to_dict(cfg), f)
        log = open(out + ".log", "w")  # noqa: SIM115 -- open while the child runs
        procs.append((out, subprocess.Popen(args, env=env, stdout=log, stderr=subprocess.STDOUT)))

    def stop_children(signum, frame):
        # `timeout` (the GPU command's backstop) signals this process only: pass it on, so no
        # run outlives the command (each keeps its metrics.csv up to its last chunk).
        for _, p in procs:
            p.terminate()
        raise SystemExit(f"stopped by signal {signum}; runs terminated")

    signal.signal(signal.SIGTERM, stop_children)
    failed = [out for out, p in procs if p.wait() != 0]
    if failed:
        raise SystemExit(f"runs failed (see their .log): {failed}")


def jobs(figure: str, budget: str, root: str, together: bool = False):
    """(config, out dir) of every run a figure needs (`together`: in --together's layout)."""
    if figure == "10":
        return [
            (
                _config(budget, "grasp", "sparse", "cacla+cmc", h),
                run_dir(root, budget, "grasp", "sparse", "cacla+cmc", h, together=False),
            )
            for h in HORIZONS
        ]
    algos = ("ddpg+cmc", "cacla+cmc") if figure == "9" else C.ALGOS
    return [
        (_config(budget, t, r, a), run_dir(root, budget, t, r, a, together=together))
        for t, r in SETTINGS[figure]
        for a in algos
    ]


def final_reward(out: str) -> dict:
    """What the table says of one run: the mean episode reward of each seed over the last 10% of
    its episodes (at least 5: 10% of a short run is 2 episodes, too few to mean anything), then
    mean and std over seeds; the episodes run, how many of them made no update in any seed
    (warm-up), and the run's wall time."""
    r = plotting.load_run(out)
    per_seed = tail_per_seed(r, "return_ext")
    warmup = int(np.sum(np.all(r["data"]["critic_loss"] == 0.0, axis=1)))
    return {
        "mean": float(per_seed.mean()),
        "std": float(per_seed.std()),
        "success": tail_per_seed(r, "success"),
        "episodes": len(r["episodes"]),
        "warmup": warmup,
        "wall_s": float(np.nanmax(r["data"]["wall_s"])),
    }


def tail_per_seed(run: dict, metric: str) -> np.ndarray:
    """Each seed's mean of `metric` over the last 10% of the episodes (at least 5)."""
    x = run["data"][metric]
    return np.nanmean(x[-stats.tail_length(len(x)) :], axis=0)


ORDERINGS = (("ddpg+cmc", "ddpg"), ("cacla+cmc", "cacla"))
"""The paper's central claim, in each setting: CMC beats the same actor rule without it."""


def orderings(budget: str, root: str) -> str:
    """Markdown table testing CMC > no CMC for each actor rule in each setting that has both
    runs: the paper's metric, the episode reward (Figs. 5 and 8: "mean episode extrinsic
    reward"), over the last 10% of episodes, per seed; on sparse reach, where the reward is +1 on
    success and 0 else, it is the success rate and is named so; on sparse grasp a toppled glass
    gives -1, so there reward and success differ and the reward is the claim's. The difference
    of the means with its 95% bootstrap interval over seeds, and the one-sided exact permutation
    test's p-value."""
    lines = [
        "| task | reward | ordering | metric (last 10%) | CMC, per seed | no CMC, per seed "
        "| difference [95% bootstrap CI] | p (one-sided exact permutation) | episodes |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    settings = dict.fromkeys((task, reward) for _, task, reward, _, _ in CLAIMS)
    for task, reward in settings:
        for cmc, base in ORDERINGS:
            a_dir, b_dir = (run_dir(root, budget, task, reward, x) for x in (cmc, base))
            if not (_has_run(a_dir) and _has_run(b_dir)):
                continue
            ra, rb = plotting.load_run(a_dir), plotting.load_run(b_dir)
            metric = "success" if (task, reward) == ("reach", "sparse") else "return_ext"
            a, b = tail_per_seed(ra, metric), tail_per_seed(rb, metric)
            lo, hi = stats.bootstrap_ci(a, b)
            fmt = "{:.2f}" if reward == "sparse" else "{:.1f}"
            seeds = lambda x, fmt=fmt: " ".join(fmt.format(v) for v in x)  # noqa: E731
            eps = f"{len(ra['episodes'])} / {len(rb['episodes'])}"
            lines.append(
                f"| {task} | {reward} | {cmc} > {base} | {metric} | {seeds(a)} | {seeds(b)} "
                f"| {fmt.format(a.mean() - b.mean())} [{fmt.format(lo)}, {fmt.format(hi)}] "
                f"| {stats.format_p(stats.permutation_p(a, b))} | {eps} |"
            )
    return "\n".join(lines) if len(lines) > 2 else ""


def horizon_runs(budget: str, root: str) -> dict[int, dict]:
    """Figure 10's runs that exist, each cut to the episodes all of them have (H = 3 is figure
    8's CACLA+CMC run, which may have run longer): horizons compare at one length."""
    runs = {}
    for h in HORIZONS:
        d = run_dir(root, budget, "grasp", "sparse", "cacla+cmc", h)
        if _has_run(d):
            runs[h] = plotting.load_run(d)
    if len(runs) < 2:
        return {}
    n = min(len(r["episodes"]) for r in runs.values())
    return {
        h: {**r, "episodes": r["episodes"][:n], "data": {k: v[:n] for k, v in r["data"].items()}}
        for h, r in runs.items()
    }


def horizons(budget: str, root: str) -> str:
    """Markdown table of figure 10: each horizon's reward and success over the last 10% of the
    episodes all horizons have, the planner's share and shift, and the paper's claim "H = 3 is
    best" tested against each other horizon (one-sided exact permutation over seeds)."""
    runs = horizon_runs(budget, root)
    if not runs:
        return ""
    lines = [
        "| H | reward, mean ± std over seeds | reward per seed | success | planner share "
        "| plan_shift | H = 3 - H [95% bootstrap CI] | p (H = 3 > H) | episodes |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    best = tail_per_seed(runs[3], "return_ext") if 3 in runs else None

    def mean_of(r, m, fmt):
        return fmt.format(tail_per_seed(r, m).mean()) if m in r["data"] else "-"

    for h, r in runs.items():
        rew = tail_per_seed(r, "return_ext")
        vs = "-", "-"
        if best is not None and h != 3:
            lo, hi = stats.bootstrap_ci(best, rew)
            vs = (
                f"{best.mean() - rew.mean():+.2f} [{lo:+.2f}, {hi:+.2f}]",
                stats.format_p(stats.permutation_p(best, rew)),
            )
        lines.append(
            f"| {h} | {rew.mean():.2f} ± {rew.std():.2f} | {' '.join(f'{x:.2f}' for x in rew)} "
            f"| {mean_of(r, 'success', '{:.2f}')} | {mean_of(r, 'planner_fraction', '{:.2f}')} "
            f"| {mean_of(r, 'plan_shift', '{:.3f}')} | {vs[0]} | {vs[1]} "
            f"| {len(r['episodes'])} |"
        )
    return "\n".join(lines)


DIAGNOSTICS = ("planner_fraction", "plan_shift", "plan_gain", "lp", "r_int_abs", "model_error")
"""What the CMC parts did, as metrics.csv logs them (train.EPISODE_METRICS): the planner's share
of the steps, how far and how much (in predicted reward) planning moved the actor's action,
learning progress, |r_int|, the latent model's error."""


def diagnostics(budget: str, root: str) -> str:
    """Markdown table of DIAGNOSTICS for each CMC run: seed means over the first and the last
    10% of episodes ("first -> last"), so a reader sees what curiosity and planning did."""
    lines = [
        "| task | reward | algo | " + " | ".join(DIAGNOSTICS) + " | episodes |",
        "| --- | --- | --- | " + " | ".join("---" for _ in DIAGNOSTICS) + " | --- |",
    ]
    for _, task, reward, algo, _ in CLAIMS:
        d = run_dir(root, budget, task, reward, algo)
        if not algo.endswith("+cmc") or not _has_run(d):
            continue
        r = plotting.load_run(d)
        cells = []
        for m in DIAGNOSTICS:
            if m not in r["data"]:
                cells.append("-")
                continue
            x = r["data"][m]
            n = stats.tail_length(len(x))
            first, last = np.nanmean(x[:n]), np.nanmean(x[-n:])
            cells.append(f"{first:.3g} -> {last:.3g}")
        lines.append(
            f"| {task} | {reward} | {algo} | " + " | ".join(cells) + f" | {len(r['episodes'])} |"
        )
    return "\n".join(lines) if len(lines) > 2 else ""


def figure_png(figure: str, budget: str, root: str, out_png: str) -> str:
    import matplotlib.pyplot as plt

    if figure == "10":
        fig, ax = plt.subplots(figsize=(5.5, 3.8), constrained_layout=True)
        runs = horizon_runs(budget, root)
        seeds = {r["data"]["return_ext"].shape[1] for r in runs.values()}
        for h, r in runs.items():
            plotting._band(
                ax,
                r["episodes"],
                r["data"]["return_ext"],
                f"H = {h}",
                max(1, len(r["episodes"]) // 25),
            )
        ax.set(
            xlabel="episode",
            ylabel="episode extrinsic reward",
            title="CACLA+CMC, sparse grasp: planning horizon\n"
            f"({budget} budget, {max(seeds, default=0)} seeds, mean ± std over seeds)",
        )
        ax.legend()
        ax.grid(alpha=0.3)
        fig.savefig(out_png, dpi=120)
        plt.close(fig)
        return out_png
    panels = SETTINGS[figure]
    fig, axes = plt.subplots(
        1, len(panels), figsize=(5.5 * len(panels), 3.8), constrained_layout=True, squeeze=False
    )
    for ax, (task, reward) in zip(axes[0], panels, strict=True):
        algos = ("ddpg+cmc", "cacla+cmc") if figure == "9" else C.ALGOS
        dirs = [run_dir(root, budget, task, reward, a) for a in algos]
        if not any(_has_run(d) for d in dirs):
            _no_runs(ax, f"{task}, {reward} reward")
            continue
        for d in dirs:
            if not _has_run(d):
                continue
            r = plotting.load_run(d)
            w = max(1, len(r["episodes"]) // 25)
            if figure == "9":
                err = r["data"]["model_error"]
                lo, hi = np.nanmin(err), np.nanmax(err)
                plotting._band(ax, r["episodes"], (err - lo) / max(hi - lo, 1e-12), r["label"], w)
            else:
                plotting._band(ax, r["episodes"], r["data"]["return_ext"], r["label"], w)
        ylabel = "normalised model error" if figure == "9" else "episode extrinsic reward"
        ax.set(xlabel="episode", ylabel=ylabel, title=f"{task}, {reward} reward")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    fig.savefig(out_png, dpi=120)
    plt.close(fig)
    return out_png


def table(budget: str, root: str) -> str:
    """Markdown table of every claim whose run exists under root/budget."""
    lines = [
        "| fig | task | reward | algo | paper | ours: last 10% of episodes (at least 5), "
        "mean ± std over seeds | success per seed | episodes (of them warm-up) | wall s "
        "| device |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for fig, task, reward, algo, paper in CLAIMS:
        d = run_dir(root, budget, task, reward, algo)
        if not _has_run(d):
            continue
        f = final_reward(d)
        with open(os.path.join(d, "config.json")) as cfg:
            seeds = json.load(cfg)["train"]["seeds"]
        device = plotting.run_device(d) or "?"
        lines.append(
            f"| {fig} | {task} | {reward} | {algo} | {paper} | {f['mean']:.2f} ± {f['std']:.2f} "
            f"({seeds} seeds) | {' '.join(f'{x:.2f}' for x in f['success'])} "
            f"| {f['episodes']} ({f['warmup']}) | {f['wall_s']:.0f} | {device} |"
        )
    hz = horizons(budget, root)
    if hz:
        lines += ["", "Figure 10, the planning horizon (CACLA+CMC, sparse grasp):", "", hz]
    order = orderings(budget, root)
    if order:
        lines += ["", "CMC against the same actor rule without it, over seeds:", "", order]
    diag = diagnostics(budget, root)
    if diag:
        lines += [
            "",
            "What the CMC parts did (seed means, first 10% of episodes -> last 10%):",
            "",
            diag,
        ]
    return "\n".join(lines)


def _int_list(flag: str, text: str) -> tuple[int, ...]:
    try:
        return tuple(int(v) for v in text.split(","))
    except ValueError:
        raise SystemExit(f"{flag}: comma-separated integers, got {text!r}") from None


def selected_jobs(a: argparse.Namespace) -> list[tuple[C.Config, str]]:
    """The figure's (config, run directory) pairs that --only, --algos and --episodes leave."""
    settings = a.only.split(",") if a.only else None
    algos = a.algos.split(",") if a.algos else None
    for name in algos or ():
        try:
            C.algo_fields(name)  # the config's own check of a shortcut name
        except C.ConfigError as e:
            raise SystemExit(f"--algos: {e}") from None
    horizons = _int_list("--horizons", a.horizons) if a.horizons else None
    if horizons and a.figure != "10":
        raise SystemExit("--horizons: only figure 10 varies the horizon")
    if horizons and not set(horizons) <= set(HORIZONS):
        raise SystemExit(f"--horizons: figure 10's horizons are {HORIZONS}, got {horizons}")
    todo = []
    if getattr(a, "together", False) and (a.figure == "10" or a.parallel):
        what = "figure 10's horizons shape the program" if a.figure == "10" else "--parallel"
        raise SystemExit(f"--together: one program per task; not with {what}")
    for cfg, out in jobs(a.figure, a.budget, a.root, getattr(a, "together", False)):
        if horizons and cfg.cmc.horizon not in horizons:
            continue
        if settings and f"{cfg.env.task}_{cfg.env.reward}" not in settings:
            continue
        if algos and C.algo_name(cfg) not in algos:
            continue
        if a.episodes:
            cfg = dataclasses.replace(
                cfg, train=dataclasses.replace(cfg.train, episodes=a.episodes)
            )
        todo.append((cfg, out))
    return todo


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument(
        "--figure", choices=("5", "8", "9", "10"), required="--single" not in (argv or sys.argv)
    )
    p.add_argument("--budget", choices=tuple(BUDGETS), default="smoke")
    p.add_argument("--root", default="results/runs", help="where the runs go (resumed if present)")
    p.add_argument("--results", default="results", help="where figN.png and REPRODUCTION.md go")
    p.add_argument("--only", default=None, help="comma-separated task_reward settings to run")
    p.add_argument(
        "--algos",
        default=None,
        help="comma-separated algos to run (default: all four; e.g. cacla,cacla+cmc, the pair a "
        "claim is about, when time allows only two)",
    )
    p.add_argument(
        "--horizons",
        default=None,
        help="figure 10 only: comma-separated horizons to run (default: 1,2,3,4,5; e.g. 1,2,4,5 "
        "when H = 3 is figure 8's CACLA+CMC run, already there)",
    )
    p.add_argument("--no-run", action="store_true", help="only plot and tabulate existing runs")
    p.add_argument("--episodes", type=int, default=None, help="override the budget's episodes")
    p.add_argument(
        "--parallel",
        action="store_true",
        help="all runs at once, one process each (default: each setting's algos one program)",
    )
    p.add_argument(
        "--together",
        action="store_true",
        help="a task's settings (both rewards) as one program of 40 runs, in root/BUDGET/TASK/"
        "REWARD/ALGO (default: a setting's 20 runs a program); authors grasp pixels on an H200: "
        "1.58 h a setting against 2.40; a GPU lever: no gain on the 2-core CPU (BENCHMARKS.md)",
    )
    p.add_argument("--time-limit", type=float, default=None, help="seconds per run (resumable)")
    p.add_argument(
        "--no-checkpoint",
        action="store_true",
        help="write no checkpoints (a last command that nothing will resume: each is GBs)",
    )
    p.add_argument("--single", default=None, help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    if a.single:  # one run of --parallel, in its own process
        with open(a.single + ".request.json") as f:
            cfg = runner.config_from_dict(json.load(f))
        _run(cfg, a.single, progress=False, time_limit=a.time_limit, checkpoint=not a.no_checkpoint)
        return
    os.makedirs(a.results, exist_ok=True)
    if not a.no_run:
        todo = selected_jobs(a)
        if a.parallel:
            _run_parallel(todo, a.time_limit, checkpoint=not a.no_checkpoint)
        elif a.figure == "10":  # H shapes the program: one program per horizon
            for cfg, out in todo:
                print(f"== grasp_sparse H={cfg.cmc.horizon} -> {out}", flush=True)
                _run(cfg, out, True, a.time_limit, checkpoint=not a.no_checkpoint)
        else:
            for program_dir, cfg, sweep in _programs(todo, a.together):
                grid = " x ".join(", ".join(v) for v in sweep.values())
                print(f"== {program_dir}: {grid} as one program", flush=True)
                _run_sweep(cfg, program_dir, sweep, a.time_limit, not a.no_checkpoint)
    png = figure_png(a.figure, a.budget, a.root, os.path.join(a.results, figure_name(a)))
    md = os.path.join(a.results, "REPRODUCTION.md")
    write_table(md, a.budget, table(a.budget, a.root))
    print(png, md)


def figure_name(a: argparse.Namespace) -> str:
    """figN.png for the `short` budget (the first GPU runs' name), figN_<budget>.png otherwise,
    so that one budget's figure never replaces another's."""
    return f"fig{a.figure}.png" if a.budget == "short" else f"fig{a.figure}_{a.budget}.png"


def write_table(md: str, budget: str, text: str) -> None:
    """Replace this budget's table between its markers; hand-written findings around it stay."""
    start, end = f"<!-- table:{budget} -->", f"<!-- /table:{budget} -->"
    doc = "# Reproduction of the paper's claims\n"
    if os.path.exists(md):
        with open(md) as f:
            doc = f.read()
    block = f"{start}\n## Budget `{budget}`\n\n{text}\n{end}"
    if start in doc and end in doc:
        doc = doc[: doc.index(start)] + block + doc[doc.index(end) + len(end) :]
    else:
        doc = doc.rstrip("\n") + "\n\n" + block + "\n"
    with open(md, "w") as f:
        f.write(doc)


if __name__ == "__main__":
    main()
