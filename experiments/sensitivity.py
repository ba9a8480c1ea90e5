"""alpha_plan chosen "empirically", as the paper did: `python -m experiments.sensitivity --preset
paper --task reach`.

For one preset (the paper's text, or the authors' code) and one sparse task, on state
observations:
  1. tune: CACLA+CMC with every alpha_plan of VALUES[preset] x 5 tuning seeds (base seed 0), ONE
     program (a sweep over the runs axis), `--episodes` episodes (1000 by default);
  2. pick: the value with the highest success over the last 10% of episodes, mean over the tuning
     seeds (ties: the smaller step);
  3. fresh: the pick against CACLA without CMC on 5 fresh seeds (base seed 100: runs 100-104 of
     the sweep's key scheme), same episodes, the two as one program.
`--ahead V ...` runs stage 3 before the pick, for candidate values, as ONE program beside the
tuning (a GPU command that cannot wait for the pick): CACLA and CACLA+CMC at each candidate, fresh
seeds. The pick is still made on the tuning seeds alone; if it is a candidate, its fresh runs are
the ones reported (the report says they ran ahead); if not, stage 3 runs it as usual.
`--one-program` runs all three stages' runs as ONE program instead (tuning and fresh seeds,
CACLA+CMC and CACLA, every value: the sweep train.seed x agent.algo x cmc.plan_lr in one/); the
pick is still made on the tuning seeds alone.
Every stage resumes what `--root` already holds, so a study that does not fit one 10-minute GPU
command goes on in the next; `--time-limit` bounds this command. `--no-run` only writes the
report (results/sensitivity_<preset>_<task>.md and .png) from the metrics on disk: every value
tried, with success, plan_shift and the planner's share, and the fresh comparison with a one-sided
exact permutation test over seeds.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from cmc_jax import config as C
from cmc_jax import plotting, runner, tasks
from experiments.stats import bootstrap_ci, format_p, permutation_p, tail_length

PHYSICS = {"warp": "MuJoCo Warp", "mujoco": "MuJoCo's C library"}
"""grasp's physics other than MJX's JAX one (env.impl), as the reports name them."""

VALUES = {
    # Two decades and more either side of each preset's starting value, in the planner's units:
    # the paper's (env units, 20x the box: alpha there is alpha / 400 in the box) and the authors'
    # (the box itself).
    # 1e4, 1e5: the first 400-episode paper study was best at its top value, 1000 (0.3 and 3
    # gave way to keep 8 points, one program of 40 runs).
    "paper": (0.01, 0.1, 1.0, 10.0, 100.0, 1000.0, 1e4, 1e5),
    # 30-1000: the first authors grid (up to 10) picked its top value on sparse reach, so the
    # grid goes on until the success turns down (results/REPRODUCTION.md).
    "authors": (1e-4, 1e-3, 3e-3, 1e-2, 3e-2, 0.1, 1.0, 10.0, 30.0, 100.0, 1000.0),
}
TUNING_SEED, FRESH_SEED, SEEDS = 0, 100, 5
REPORT_METRICS = ("success", "plan_shift", "planner_fraction", "r_int_abs", "return_ext")


def study_dir(root: str, preset: str, task: str, suffix: str = "") -> str:
    return os.path.join(root, f"{preset}_{task}_sparse_state{suffix}")


def base_config(
    preset: str,
    task: str,
    episodes: int,
    algo: str = "cacla+cmc",
    impl: str = "jax",
    noise_std: float | None = None,
) -> C.Config:
    """A study's runs: `impl` "warp" steps grasp's physics on MuJoCo Warp (2.3x faster on a
    GPU, BENCHMARKS.md); a study resumes only with the impl it started with. `noise_std`
    (degrees): another exploration noise than the preset's, a study of its own (noise_suffix)."""
    base = C.preset(preset)
    if noise_std is not None:
        base = C.replace(base, agent={"noise_std": noise_std})
    cfg = C.replace(
        base,
        env={"task": task, "reward": "sparse", "obs": "state", "impl": impl},
        train={
            "episodes": episodes,
            "seeds": SEEDS,
            "seed": TUNING_SEED,
            "episodes_per_chunk": 50,
            "checkpoint_every": 250,
        },
    )
    return C.with_algo(cfg, algo)


def study_config(args) -> C.Config:
    """base_config of the study the command line names (its preset, task, episodes, impl and
    noise)."""
    return base_config(
        args.preset, args.task, args.episodes, impl=args.impl, noise_std=args.noise_std
    )


def noise_suffix(noise_std: float) -> str:
    """The study directory's and report's suffix of a study at another noise: "_noise20"."""
    return f"_noise{noise_std:g}"


def _has_sweep(out: str) -> bool:
    return os.path.exists(os.path.join(out, "sweep.json"))


def _points(out: str) -> list[str]:
    """Every point's directory of the sweep in `out`."""
    with open(os.path.join(out, "sweep.json")) as f:
        return [os.path.join(out, name) for name in json.load(f)["variants"]]


def _done(out: str, episodes: int) -> bool:
    """Whether the run (or every point of the sweep) in `out` has its episodes."""
    if _has_sweep(out):
        return all(_done(d, episodes) for d in _points(out))
    if plotting.metrics_path(out) is None:
        return False
    return plotting.load_run(out)["episodes"].max() >= episodes


def tail_stats(run_dir: str) -> dict:
    """Per metric: the per-seed means over the last 10% of episodes (at least 5, as every table
    of results/), and episodes done."""
    r = plotting.load_run(run_dir)
    k = tail_length(len(r["episodes"]))
    stats = {m: np.nanmean(r["data"][m][-k:], axis=0) for m in REPORT_METRICS}
    return {"episodes": int(r["episodes"].max()), "tail": k, **stats}


def variant_dirs(tune: str) -> list[tuple[float, str]]:
    """(alpha, directory) of each tuning point: the points of a tune/ sweep, or of a one-program
    study (ONE) those of the tuning seeds' CACLA+CMC."""
    with open(os.path.join(tune, "sweep.json")) as f:
        sweep = json.load(f)
    values = sweep["sweep"]["cmc.plan_lr"]
    if "train.seed" in sweep["sweep"]:
        return [(v, one_point(tune, TUNING_SEED, "cacla+cmc", v)) for v in values]
    return [
        (v, os.path.join(tune, name)) for v, name in zip(values, sweep["variants"], strict=True)
    ]


ONE = "one"
"""A study run as ONE program (--one-program): tuning and fresh seeds, CACLA+CMC and CACLA, every
alpha: train.seed x agent.algo x cmc.plan_lr, points named as runner.sweep_variants names them."""


def one_point(one: str, seed: int, algo: str, alpha: float) -> str:
    return os.path.join(one, f"seed={seed}", algo, f"plan_lr={alpha:g}")


def tune_dir(out: str) -> str:
    """Where a study's tuning points are listed: out/one for a one-program study, else out/tune."""
    one = os.path.join(out, ONE)
    return one if _has_sweep(one) else os.path.join(out, "tune")


def sweep_values(d: str) -> list[float]:
    """The alphas a sweep in `d` runs."""
    with open(os.path.join(d, "sweep.json")) as f:
        return list(json.load(f)["sweep"]["cmc.plan_lr"])


def pick(tune: str) -> float:
    """The alpha of the highest mean tail success over the tuning seeds (the smaller on ties)."""
    scored = [(float(np.mean(tail_stats(d)["success"])), -v, v) for v, d in variant_dirs(tune)]
    return max(scored)[2]


FRESH, AHEAD = "fresh", "fresh_ahead"
ALGOS = ("cacla+cmc", "cacla")


def fresh_dirs(out: str, alpha: float) -> dict[str, str]:
    """The fresh runs of the pick `alpha`, per algo, where they have metrics: the pick's point of
    fresh/ (stage 3), of fresh_ahead/ (--ahead) or of one/'s fresh seeds (--one-program), or
    fresh_<algo>/ (studies before stage 3 was one program)."""
    found = {}
    for algo in ALGOS:
        points = [os.path.join(out, d, algo, f"plan_lr={alpha:g}") for d in (FRESH, AHEAD)]
        points.append(one_point(os.path.join(out, ONE), FRESH_SEED, algo, alpha))
        for d in [os.path.join(out, f"fresh_{algo}"), *points]:
            if plotting.metrics_path(d) is not None:
                found[algo] = d
                break
    return found


def run_fresh(args, d: str, values, time_limit_s: float | None) -> None:
    """CACLA+CMC and CACLA at each alpha of `values` on the fresh seeds: ONE program (a mixed
    sweep), resumed where `d` holds it."""
    values = sweep_values(d) if _has_sweep(d) else list(values)
    cfg = C.replace(
        study_config(args),
        train={"seed": FRESH_SEED},
    )
    runner.run(
        cfg,
        d,
        resume=os.path.isdir(d),
        sweep={"agent.algo": ALGOS, "cmc.plan_lr": tuple(values)},
        time_limit_s=time_limit_s,
        progress=args.progress,
    )


def run_ahead(args) -> None:
    d = os.path.join(study_dir(args.root, args.preset, args.task, args.suffix), AHEAD)
    if _has_sweep(d) and sorted(sweep_values(d)) != sorted(args.ahead):
        raise SystemExit(f"{d} ran ahead for {sweep_values(d)}, not {list(args.ahead)}")
    run_fresh(args, d, args.ahead, args.time_limit)


def run_one_program(args) -> None:
    """The whole study as ONE program (ONE): on a card where the runs are latency-bound, its 160
    runs cost about what the 40 tuning runs do, where tuning and fresh seeds as two programs
    cost the two. The pick is still made on the tuning seeds alone."""
    d = os.path.join(study_dir(args.root, args.preset, args.task, args.suffix), ONE)
    values = sweep_values(d) if _has_sweep(d) else VALUES[args.preset]
    runner.run(
        study_config(args),
        d,
        resume=os.path.isdir(d),
        sweep={
            "train.seed": (TUNING_SEED, FRESH_SEED),
            "agent.algo": ALGOS,
            "cmc.plan_lr": tuple(values),
        },
        time_limit_s=args.time_limit,
        progress=args.progress,
    )
    if not _done(d, args.episodes):
        print(f"one program: out of time; run again to resume {d}")


def run_study(args) -> None:
    out = study_dir(args.root, args.preset, args.task, args.suffix)
    t0 = time.perf_counter()

    def left():
        return None if args.time_limit is None else args.time_limit - (time.perf_counter() - t0)

    if args.one_program or _has_sweep(os.path.join(out, ONE)):
        run_one_program(args)
        return
    tune = os.path.join(out, "tune")
    if not _done(tune, args.episodes):
        cfg = study_config(args)
        # A study resumes with the grid it started with (VALUES may have grown since).
        values = sweep_values(tune) if _has_sweep(tune) else VALUES[args.preset]
        runner.run(
            cfg,
            tune,
            resume=os.path.isdir(tune),
            sweep={"cmc.plan_lr": tuple(values)},
            time_limit_s=left(),
            progress=args.progress,
        )
    if not _done(tune, args.episodes):
        print(f"tune: out of time; run again to resume {tune}")
        return
    alpha = pick(tune)
    print(f"pick: alpha_plan = {alpha:g}")
    found = fresh_dirs(out, alpha)
    if len(found) == 2 and all(_done(d, args.episodes) for d in found.values()):
        return
    ahead = os.path.join(out, AHEAD)
    if _has_sweep(ahead) and alpha in sweep_values(ahead):
        print(f"fresh: the pick's runs are {ahead}'s; run --ahead again to finish them")
        return
    if left() is not None and left() < 30:
        print(f"fresh: out of time; run again to resume {os.path.join(out, FRESH)}")
        return
    run_fresh(args, os.path.join(out, FRESH), (alpha,), left())


def report(root: str, preset: str, task: str, results: str, suffix: str = "") -> str | None:
    """Write results/sensitivity_<preset>_<task><suffix>.md and .png; the markdown (None: no
    runs). `suffix` names an earlier study kept beside the current one (e.g. "_grid1")."""
    out = study_dir(root, preset, task, suffix)
    tune = tune_dir(out)
    if not os.path.exists(os.path.join(tune, "sweep.json")):
        return None
    import matplotlib.pyplot as plt

    rows, curves = [], []
    for v, d in variant_dirs(tune):
        if plotting.metrics_path(d) is None:
            continue
        s = tail_stats(d)
        rows.append((v, s))
        curves.append(d)
    if not rows:
        return None
    units = "env units (the box step is alpha / 400)" if preset == "paper" else "the box [-1, 1]"
    eps = rows[0][1]["episodes"]
    tuned = runner.load_config(os.path.join(tune, "config.json"))
    physics = f", physics on {PHYSICS[tuned.env.impl]}" if tuned.env.impl in PHYSICS else ""
    own = C.preset(preset).agent.noise_std
    if tuned.agent.noise_std != own:
        physics += (
            f", exploration noise std {tuned.agent.noise_std:g} degrees (the preset's {own:g})"
        )
    lines = [
        f"### alpha_plan sensitivity: `{preset}` preset, sparse {task}, state observations"
        + physics,
        "",
        f"CACLA+CMC, {SEEDS} tuning seeds (base seed {TUNING_SEED}), {eps} episodes each, alpha in "
        f"{units}; every value tried. Means over the last {rows[0][1]['tail']} episodes "
        "(10%), then mean +- std over seeds.",
        "",
        "| alpha_plan | success | per seed | plan_shift | planner share | abs r_int |",
        "|---|---|---|---|---|---|",
    ]
    for v, s in rows:
        per_seed = " ".join(f"{x:.2f}" for x in s["success"])
        lines.append(
            f"| {v:g} | {s['success'].mean():.3f} +- {s['success'].std():.3f} | {per_seed} | "
            f"{s['plan_shift'].mean():.4f} | {s['planner_fraction'].mean():.3f} | "
            f"{s['r_int_abs'].mean():.3f} |"
        )
    picked = pick(tune) if eps >= _episodes_of(tune) else None
    fresh = fresh_dirs(out, picked) if picked is not None else {}
    if picked is not None:
        lines += ["", f"Pick (highest mean tuning success, smaller on ties): **{picked:g}**."]
    if any(os.sep + AHEAD + os.sep in d for d in fresh.values()):
        cands = ", ".join(f"{v:g}" for v in sweep_values(os.path.join(out, AHEAD)))
        lines += [
            "",
            f"The fresh runs ran ahead of the pick, beside the tuning, as one program of "
            f"CACLA and CACLA+CMC at candidates {cands}; the pick was made on the tuning seeds "
            "alone.",
        ]
    if tune.endswith(os.sep + ONE) and picked is not None:
        points = [(v, one_point(tune, FRESH_SEED, "cacla+cmc", v)) for v in sweep_values(tune)]
        others = [(v, d) for v, d in points if plotting.metrics_path(d)]
        lines += [
            "",
            "Tuning and fresh seeds ran as ONE program (CACLA and CACLA+CMC at every alpha on "
            "both seed blocks); the pick was made on the tuning seeds alone. CACLA+CMC's fresh "
            "success at every alpha, for the record: "
            + ", ".join(f"{v:g}: {tail_stats(d)['success'].mean():.3f}" for v, d in others)
            + ".",
        ]
    baseline = tuning_baseline(tune) if tune.endswith(os.sep + ONE) else None
    if baseline is not None:
        lines += baseline_lines(baseline, rows)
    if len(fresh) == 2:
        a, b = (tail_stats(fresh[k]) for k in ALGOS)
        p = permutation_p(a["success"], b["success"])
        lo, hi = bootstrap_ci(a["success"], b["success"])
        lines += [
            "",
            f"Fresh seeds (base seed {FRESH_SEED}), {a['episodes']} / {b['episodes']} episodes: "
            f"CACLA+CMC {a['success'].mean():.3f} +- {a['success'].std():.3f} "
            f"({' '.join(f'{x:.2f}' for x in a['success'])}) vs CACLA "
            f"{b['success'].mean():.3f} +- {b['success'].std():.3f} "
            f"({' '.join(f'{x:.2f}' for x in b['success'])}); difference "
            f"{a['success'].mean() - b['success'].mean():+.3f}, bootstrap 95% [{lo:+.3f}, "
            f"{hi:+.3f}]; one-sided exact permutation test of CMC > no CMC over seeds: "
            f"p = {format_p(p)}.",
        ]
    lines += second_block_lines(out, tune)
    lines += untrained_model_lines(out, picked)
    md = "\n".join(lines) + "\n"
    base = os.path.join(results, f"sensitivity_{preset}_{task}{suffix}")
    os.makedirs(results, exist_ok=True)  # a --results folder of its own, as on the GPU
    with open(base + ".md", "w") as f:
        f.write(md)

    fig, axes = plt.subplots(1, 3, figsize=(13.5, 3.6), constrained_layout=True)
    vs = np.array([v for v, _ in rows])
    for ax, m, label in zip(
        axes,
        ("success", "plan_shift", "planner_fraction"),
        ("success (last 10%)", "plan_shift", "planner share"),
        strict=True,
    ):
        mean = np.array([s[m].mean() for _, s in rows])
        std = np.array([s[m].std() for _, s in rows])
        ax.errorbar(vs, mean, yerr=std, marker="o", capsize=3, label="CACLA+CMC (tuning)")
        if m == "success" and baseline is not None:
            ax.axhline(baseline.mean(), color="0.4", ls=":", lw=1.2, label="CACLA, tuning seeds")
            fresh_cmc = [
                (v, tail_stats(d)["success"].mean())
                for v, d in ((v, one_point(tune, FRESH_SEED, "cacla+cmc", v)) for v in vs)
                if plotting.metrics_path(d)
            ]
            if fresh_cmc:
                x, y = np.array(fresh_cmc).T
                ax.plot(x, y, "s", color="0.5", ms=4, label="CACLA+CMC, fresh seeds")
        if m == "success" and "cacla" in fresh:
            c = tail_stats(fresh["cacla"])["success"]
            ax.axhline(c.mean(), color="k", ls="--", lw=1, label="CACLA, fresh seeds")
        ax.set(xscale="log", xlabel=f"alpha_plan ({units.split(' (')[0]})", title=label)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    noise = "" if tuned.agent.noise_std == own else f", noise std {tuned.agent.noise_std:g} deg"
    fig.suptitle(f"{preset} preset, sparse {task}, state{noise}, {eps} episodes x {SEEDS} seeds")
    fig.savefig(base + ".png", dpi=110)
    plt.close(fig)
    return md


def tuning_baseline(one: str) -> np.ndarray | None:
    """CACLA's tail success on the tuning seeds of a one-program study, [copies, seeds]: the
    study runs CACLA at every alpha, which it never uses (the planner never acts), so each copy
    is one program of the same runs; None before every copy has metrics."""
    dirs = [one_point(one, TUNING_SEED, "cacla", v) for v in sweep_values(one)]
    if not all(plotting.metrics_path(d) for d in dirs):
        return None
    return np.stack([tail_stats(d)["success"] for d in dirs])


def baseline_lines(copies: np.ndarray, rows: list[tuple[float, dict]]) -> list[str]:
    """The report's lines for CACLA on the tuning seeds: its mean, each seed's mean and range
    over the copies (on the CPU the copies are the same rows; on a GPU the order of its float
    sums differs between them, and a chaotic run turns that into another run), and each
    alpha's CACLA+CMC against it, seed by seed."""
    n = len(copies)
    per_seed = " ".join(
        f"{m:.2f} ({lo:.2f}-{hi:.2f})"
        for m, lo, hi in zip(copies.mean(0), copies.min(0), copies.max(0), strict=True)
    )
    ref = copies.mean(0)
    diffs = ", ".join(f"{v:g}: {(s['success'] - ref).mean():+.3f}" for v, s in rows)
    return [
        "",
        f"CACLA on the tuning seeds (the program ran it once per alpha, {n} copies of the same "
        f"runs: the planner never acts in them): success {copies.mean():.3f}; per seed, the mean "
        f"over copies and their range: {per_seed}. Where the copies differ, they measure how far "
        "one seed's run moves under the device's float rounding alone. CACLA+CMC minus this "
        f"CACLA on the same seeds, at each alpha: {diffs}.",
    ]


SECOND_TUNE, SECOND_FRESH = "tune_b", "fresh_b_{algo}"
"""A second block of seeds where 5 could not choose: 5 more tuning seeds (base seed
SECOND_TUNING_SEED) of the leading values, and 5 more fresh seeds (base SECOND_FRESH_SEED)."""
SECOND_TUNING_SEED, SECOND_FRESH_SEED = 5, 105


def second_block_lines(out: str, tune: str) -> list[str]:
    """The report's lines for a study's second block (none without one): each leading value's
    success over all 10 tuning seeds and the pick they make, then the pick's 10 fresh seeds
    against CACLA's, each block alone and pooled."""
    more = os.path.join(out, SECOND_TUNE)
    second = {k: os.path.join(out, SECOND_FRESH.format(algo=k)) for k in ALGOS}
    has_fresh = all(plotting.metrics_path(d) is not None for d in second.values())
    if not os.path.exists(os.path.join(more, "sweep.json")):
        if not has_fresh:
            return []
        # Fresh seeds alone: the pick of the 5 tuning seeds stands.
        picked, lines = (
            pick(tune),
            [
                "",
                f"**Second block.** 5 more fresh seeds (base seed {SECOND_FRESH_SEED}) of the pick "
                "and of CACLA, decided after the first block's fresh seeds had been seen, so every "
                "block is reported alone and pooled.",
            ],
        )
    else:
        first = dict(variant_dirs(tune))
        lines = [
            "",
            "**Second block.** Where 5 tuning seeds could not choose between the leading values, "
            f"5 more tuning seeds (base seed {SECOND_TUNING_SEED}) of them ran, then 5 more fresh "
            f"seeds (base seed {SECOND_FRESH_SEED}) of the 10-seed pick and of CACLA. Both were "
            "decided after the first block's fresh seeds had been seen, so every block is "
            "reported alone and pooled.",
            "",
            "| alpha_plan | success, 10 tuning seeds | per seed, second block | plan_shift |",
            "|---|---|---|---|",
        ]
        scored = []
        for v, d in variant_dirs(more):
            b, a = tail_stats(d), tail_stats(first[v])
            both = np.concatenate([a["success"], b["success"]])
            scored.append((float(both.mean()), -v, v))
            lines.append(
                f"| {v:g} | {both.mean():.3f} +- {both.std():.3f} | "
                f"{' '.join(f'{x:.2f}' for x in b['success'])} | {b['plan_shift'].mean():.4f} |"
            )
        picked = max(scored)[2]
        lines += ["", f"Pick over the 10 tuning seeds: **{picked:g}**."]
    blocks = [fresh_dirs(out, picked), second]
    if len(blocks[0]) < 2 or not has_fresh:
        return lines
    stats = [{k: tail_stats(b[k])["success"] for k in ALGOS} for b in blocks]
    pooled = {k: np.concatenate([s[k] for s in stats]) for k in ALGOS}
    for name, s in (
        (f"first block (base seed {FRESH_SEED})", stats[0]),
        (f"second block (base seed {SECOND_FRESH_SEED})", stats[1]),
        ("both, 10 fresh seeds", pooled),
    ):
        a, b = s["cacla+cmc"], s["cacla"]
        lo, hi = bootstrap_ci(a, b)
        lines.append(
            f"- Fresh seeds, {name}: CACLA+CMC {a.mean():.3f} +- {a.std():.3f} vs CACLA "
            f"{b.mean():.3f} +- {b.std():.3f}; difference {a.mean() - b.mean():+.3f} "
            f"[{lo:+.3f}, {hi:+.3f}], p = {format_p(permutation_p(a, b))}."
        )
    return lines


UNTRAINED = "fresh_untrained_model"
"""The pick on the first block's fresh seeds with a latent model that never learns (lr_model 0):
the same steps and switch with a model that cannot predict, against the pick's own fresh runs."""


def untrained_model_lines(out: str, picked: float | None) -> list[str]:
    """The untrained-model ablation's lines, where its runs exist: is the gain the model's, or
    the large step's? Its config must be the pick's with lr_model 0 on the fresh seeds."""
    d = os.path.join(out, UNTRAINED)
    fresh = fresh_dirs(out, picked) if picked is not None else {}
    if plotting.metrics_path(d) is None or len(fresh) < 2:
        return []
    cfg = runner.load_config(os.path.join(d, "config.json"))
    seed, lr, alpha = cfg.train.seed, cfg.cmc.lr_model, cfg.cmc.plan_lr
    if (seed, lr, alpha) != (FRESH_SEED, 0.0, picked):
        return [
            "",
            f"(`{UNTRAINED}/` is not the pick's ablation: seed {seed}, lr_model {lr}, "
            f"alpha {alpha:g}; not reported.)",
        ]
    u = tail_stats(d)
    lines = [
        "",
        f"**Untrained model** (the pick, {u['episodes']} episodes, fresh seeds base {FRESH_SEED}, "
        f"lr_model 0): CACLA+CMC {u['success'].mean():.3f} +- {u['success'].std():.3f} "
        f"({' '.join(f'{x:.2f}' for x in u['success'])}), plan_shift "
        f"{u['plan_shift'].mean():.3f}, planner share {u['planner_fraction'].mean():.3f}.",
    ]
    here, there = (_device(x) for x in (d, fresh["cacla+cmc"]))
    if len({here, there, _device(fresh["cacla"])}) > 1:
        lines[-1] += (
            f" It ran on the {here}, the pick's fresh runs on the {there}: the same seeds, "
            "other float rounding."
        )
    ref = {k: tail_stats(fresh[k])["success"] for k in ALGOS}
    for name, a, b in (
        ("untrained model > CACLA", u["success"], ref["cacla"]),
        ("learned model > untrained", ref["cacla+cmc"], u["success"]),
    ):
        lo, hi = bootstrap_ci(a, b)
        lines.append(
            f"- {name}: {a.mean() - b.mean():+.3f} [{lo:+.3f}, {hi:+.3f}], one-sided p = "
            f"{format_p(permutation_p(a, b))}."
        )
    return lines


def _device(run_dir: str) -> str:
    """The device a run ran on, as a sentence names it ("CPU", "NVIDIA H200")."""
    return (plotting.run_device(run_dir) or "unknown machine").upper()


def _episodes_of(run_dir: str) -> int:
    with open(os.path.join(run_dir, "config.json")) as f:
        return int(json.load(f)["train"]["episodes"])


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--preset", choices=tuple(VALUES), required=True)
    p.add_argument("--task", choices=tasks.names(), required=True)
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--root", default="results/sensitivity")
    p.add_argument("--results", default="results")
    p.add_argument("--time-limit", type=float, default=None)
    p.add_argument(
        "--impl",
        choices=C.choices(C.EnvConfig, "impl"),
        default="jax",
        help="grasp's physics: MJX's JAX (default), MuJoCo Warp (faster on a GPU) or MuJoCo's "
        "C library on the host (envs/grasp.py's impl 'mujoco')",
    )
    p.add_argument("--no-run", action="store_true", help="only write the report")
    p.add_argument(
        "--one-program",
        action="store_true",
        help="tuning and fresh seeds, CACLA+CMC and CACLA, every alpha: one program (GPU)",
    )
    p.add_argument("--no-progress", dest="progress", action="store_false")
    p.add_argument("--suffix", default="", help="with --no-run: report an earlier study")
    p.add_argument(
        "--noise-std",
        type=float,
        default=None,
        help="exploration noise (degrees) instead of the preset's: a study of its own, "
        "in <study>_noise<V> and reported as sensitivity_<preset>_<task>_noise<V>",
    )
    p.add_argument(
        "--ahead",
        type=float,
        nargs="+",
        help="only run the fresh seeds, before the pick, for these candidate alphas",
    )
    args = p.parse_args(argv)
    if args.noise_std is not None and args.suffix:
        raise SystemExit("--noise-std names its own study (suffix _noise<V>): drop --suffix")
    if args.impl != "jax" and args.task != "grasp":
        raise SystemExit(f"--impl {args.impl} is grasp's (reach has no contacts to speed up)")
    if args.ahead and (args.no_run or args.suffix):
        raise SystemExit("--ahead runs the fresh seeds; it takes neither --no-run nor --suffix")
    if not args.ahead and not args.no_run and args.suffix:
        raise SystemExit("--suffix is for --no-run reports of earlier studies")
    if args.noise_std is not None:  # checked above as the user gave it; now the study's own
        args.suffix = noise_suffix(args.noise_std)
    if args.ahead:
        run_ahead(args)
        return
    if not args.no_run:
        run_study(args)
    md = report(args.root, args.preset, args.task, args.results, args.suffix)
    where = study_dir(args.root, args.preset, args.task, args.suffix)
    print(md if md else f"no runs under {where}")


if __name__ == "__main__":
    main()
