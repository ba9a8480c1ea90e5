"""The ablations of issue 20: on state vectors, one per suspected cause of CMC = no CMC at 10K
episodes, and the pixel track's CMC against no CMC; each run against its baseline on the same
seeds, as a table and a figure, per setting.

    python -m experiments.ablations [--setting reach_sparse|grasp_sparse|pixels_reach_sparse|
                                               paper_grasp_sparse] [--root results/runs]

reads the runs (their commands are in results/REPRODUCTION.md, "Full length on state vectors",
"The pixel track's first run" and, for the paper's-text reading at the authors' noise,
"alpha_plan chosen empirically")
and writes results/ablations_<setting>.md and .png; runs not present are left out of both.
"""

from __future__ import annotations

import argparse
import os

import numpy as np

from cmc_jax import plotting
from experiments import reproduce, stats

Runs = str | tuple[str, ...]
"""A run's directory under --root, or several whose seeds are pooled as one run's (the same
settings on other seeds: a 5-seed run and its 5-seed continuation on fresh seeds)."""


def _comparisons(setting: str) -> tuple[tuple[str, Runs, Runs], ...]:
    """(what is tested, run, baseline) of a setting: paths under --root; authors preset, state
    observations, 10K episodes (or as many as both runs have), 5 seeds unless pooled."""
    main, abl = os.path.join("state", setting), os.path.join("state_ablations", setting)
    if setting == "reach_sparse":
        return (
            ("CMC as the authors' code (alpha 0.01)", f"{main}/cacla+cmc", f"{main}/cacla"),
            (
                "alpha 30, the pick of the 1000-episode study (its tuning seeds 0-4)",
                f"{abl}/plan_lr=30",
                f"{main}/cacla",
            ),
            (
                "alpha 30 on fresh seeds 100-104",
                f"{abl}/seeds100_plan_lr=30/cacla+cmc/lr_model=0.001",
                f"{abl}/seeds100_plan_lr=30/cacla/lr_model=0.001",
            ),
            (
                "alpha 30 on 10 fresh seeds (100-104 and 105-109 pooled)",
                (
                    f"{abl}/seeds100_plan_lr=30/cacla+cmc/lr_model=0.001",
                    f"{abl}/seeds105_plan_lr=30/cacla+cmc",
                ),
                (
                    f"{abl}/seeds100_plan_lr=30/cacla/lr_model=0.001",
                    f"{abl}/seeds105_plan_lr=30/cacla",
                ),
            ),
            (
                "alpha 30, fresh seeds, an untrained latent model (lr_model 0): the plan's "
                "direction without learning",
                f"{abl}/seeds100_plan_lr=30/cacla+cmc/lr_model=0",
                f"{abl}/seeds100_plan_lr=30/cacla/lr_model=0.001",
            ),
            (
                "the learned model against the untrained one (both alpha 30, fresh seeds)",
                f"{abl}/seeds100_plan_lr=30/cacla+cmc/lr_model=0.001",
                f"{abl}/seeds100_plan_lr=30/cacla+cmc/lr_model=0",
            ),
            (
                "exploration noise std 2 degrees (0.1 of the box) instead of 20",
                f"{abl}/noise_std=2/cacla+cmc",
                f"{abl}/noise_std=2/cacla",
            ),
            (
                "r_int kept alive: the decay 1/(1 + D t) on the episode's step, not the global one",
                f"{abl}/decay_clock=episode_step",
                f"{main}/cacla",
            ),
        )
    if setting == "grasp_sparse":
        return (
            ("CACLA: CMC as the authors' code (alpha 0.01)", f"{main}/cacla+cmc", f"{main}/cacla"),
            ("DDPG: CMC as the authors' code (alpha 0.01)", f"{main}/ddpg+cmc", f"{main}/ddpg"),
            (
                "CACLA: alpha 30, sparse reach's pick (not tuned on grasp; seeds 0-4, the "
                "baseline's)",
                f"{abl}/plan_lr=30/cacla+cmc",
                f"{main}/cacla",
            ),
            (
                "DDPG: alpha 30, sparse reach's pick (not tuned on grasp)",
                f"{abl}/plan_lr=30/ddpg+cmc",
                f"{main}/ddpg",
            ),
        )
    if setting == "pixels_reach_sparse":  # the pixel track (84x84, one program on a GPU)
        pix = "pixels_authors/reach_sparse/seeds100_plan_lr=30"
        return (
            (
                "pixels (84x84): alpha 30, the state track's pick (not tuned on pixels), fresh "
                "seeds 100-109, CACLA and CACLA+CMC as one 20-run program",
                f"{pix}/cacla+cmc",
                f"{pix}/cacla",
            ),
        )
    if setting == "paper_grasp_sparse":  # the paper's-text reading, a 300-episode CPU pilot
        pilot = "state_paper/grasp_sparse_noise20_pilot"
        study = "../sensitivity/paper_grasp_sparse_state/one/seed=0"  # its tuning seeds 0-4
        fresh = "state_paper/grasp_sparse_noise20_seeds100"  # the pilot's pair on fresh seeds
        study_fresh = "../sensitivity/paper_grasp_sparse_state/one/seed=100"

        def pool(run: str) -> tuple[str, str]:  # seeds 0-4 and the same run on seeds 5-9
            return f"{pilot}/{run}", f"{pilot}/seeds5/{run}"

        return (
            (
                "noise 20 degrees (the authors' std 1 of the box) instead of the reading's 1: "
                "CACLA+CMC at alpha 0.1 env units (the noise-1 study's pick), tuning seeds 0-4",
                f"{pilot}/enabled=true",
                f"{pilot}/enabled=false",
            ),
            (
                "CACLA at noise 20 against CACLA at noise 1 (the study's copy at alpha 0.1, "
                "H200; the same seeds 0-4)",
                f"{pilot}/enabled=false",
                f"{study}/cacla/plan_lr=0.1",
            ),
            (
                "CACLA+CMC (alpha 0.1) at noise 20 against noise 1 (the study's run, H200; the "
                "same seeds 0-4)",
                f"{pilot}/enabled=true",
                f"{study}/cacla+cmc/plan_lr=0.1",
            ),
            (
                "noise 20: CACLA+CMC without r_int in the reward (decay D = 1e6: r_int / (1 + D t) "
                "~ 0; the planner and the switch as before) against CACLA",
                f"{pilot}/no_r_int",
                f"{pilot}/enabled=false",
            ),
            (
                "noise 20: CACLA+CMC without r_int against CACLA+CMC with it (D = 0.1)",
                f"{pilot}/no_r_int",
                f"{pilot}/enabled=true",
            ),
            (
                "noise 1: alpha 0.001 env units, a decade below the study's grid (CPU, MJX's JAX "
                "physics; tuning seeds 0-4) against CACLA (the study's copy at alpha 0.1, H200)",
                "state_paper/grasp_sparse_alpha0.001",
                f"{study}/cacla/plan_lr=0.1",
            ),
            (
                "noise 1: alpha 0.001 (CPU) against the study's pick, alpha 0.1 (H200)",
                "state_paper/grasp_sparse_alpha0.001",
                f"{study}/cacla+cmc/plan_lr=0.1",
            ),
            (
                "noise 20: CACLA+CMC (alpha 0.1) against CACLA on fresh seeds 100-104, 1000 "
                "episodes (the pilot's pair, nothing tuned at this noise)",
                f"{fresh}/enabled=true",
                f"{fresh}/enabled=false",
            ),
            (
                "fresh seeds 100-104: CACLA at noise 20 against CACLA at noise 1 (the study's "
                "fresh copy at alpha 0.1, H200)",
                f"{fresh}/enabled=false",
                f"{study_fresh}/cacla/plan_lr=0.1",
            ),
            (
                "fresh seeds 100-104: CACLA+CMC (alpha 0.1) at noise 20 against noise 1 (the "
                "study's fresh run, H200)",
                f"{fresh}/enabled=true",
                f"{study_fresh}/cacla+cmc/plan_lr=0.1",
            ),
            *(
                (f"{what}, 10 seeds (tuning seeds 0-9: 5-9 pooled in)", pool(a), pool(b))
                for what, a, b in (
                    (
                        "noise 20: CACLA+CMC (alpha 0.1) against CACLA",
                        "enabled=true",
                        "enabled=false",
                    ),
                    (
                        "noise 20: CACLA+CMC without r_int against CACLA",
                        "no_r_int",
                        "enabled=false",
                    ),
                    (
                        "noise 20: CACLA+CMC without r_int against with it",
                        "no_r_int",
                        "enabled=true",
                    ),
                )
            ),
        )
    raise ValueError(f"no ablations for setting {setting!r}; have {SETTINGS}")


SETTINGS = ("reach_sparse", "grasp_sparse", "pixels_reach_sparse", "paper_grasp_sparse")
DIAGNOSTICS = ("planner_fraction", "plan_shift", "r_int_abs")


def _paths(root: str, runs: Runs) -> tuple[str, ...]:
    return tuple(os.path.join(root, d) for d in ((runs,) if isinstance(runs, str) else runs))


def _load(paths: tuple[str, ...]) -> dict:
    """One run, or several pooled: their seeds side by side over the episodes all of them have."""
    loaded = [plotting.load_run(p) for p in paths]
    n = min(len(r["episodes"]) for r in loaded)
    return {
        **loaded[0],
        "episodes": loaded[0]["episodes"][:n],
        "data": {
            k: np.concatenate([r["data"][k][:n] for r in loaded], axis=1) for k in loaded[0]["data"]
        },
    }


def _upto(ra: dict, rb: dict) -> tuple[dict, dict]:
    """Both runs cut to the episodes both have done."""
    n = min(len(ra["episodes"]), len(rb["episodes"]))

    def cut(r):
        return {
            **r,
            "episodes": r["episodes"][:n],
            "data": {k: v[:n] for k, v in r["data"].items()},
        }

    return cut(ra), cut(rb)


def _toppled(run: dict) -> dict:
    """The run with a 'toppled' column: sparse grasp's episode reward is +1 (success), -1 (the
    glass toppled; both end the episode) or 0, so an episode toppled where its reward is -1."""
    return {**run, "data": {**run["data"], "toppled": (run["data"]["return_ext"] < -0.5) * 1.0}}


def table(root: str, setting: str = "reach_sparse") -> tuple[str, list[tuple[str, dict, dict]]]:
    """Markdown of every comparison whose runs exist, and those comparisons as (what, run,
    baseline), both loaded and cut to the episodes both have (the figure draws them). Success
    per seed with its test; the episode reward (the paper's figures' metric) with its own p; on
    sparse grasp the share of episodes that toppled the glass (reward = success - toppled)."""
    grasp = "grasp" in setting
    head = (
        "| ablation | success, run (per seed) | success, baseline (per seed) | difference "
        "[95% bootstrap CI] | p (one-sided exact permutation) | episode reward, run / baseline "
        "(p) |"
        + (" toppled, run / baseline |" if grasp else "")
        + " planner share / plan shift / abs r_int of the run | episodes |"
    )
    lines = [head, "|" + " --- |" * (head.count("|") - 1)]
    done = []
    for what, a_runs, b_runs in _comparisons(setting):
        a_path, b_path = _paths(root, a_runs), _paths(root, b_runs)
        if not all(reproduce._has_run(p) for p in a_path + b_path):
            continue
        # Compared over the episodes both have (a run stopped early against a finished one).
        ra, rb = _upto(_load(a_path), _load(b_path))
        tail = reproduce.tail_per_seed
        a, b = tail(ra, "success"), tail(rb, "success")
        lo, hi = stats.bootstrap_ci(a, b)
        ret_a, ret_b = tail(ra, "return_ext"), tail(rb, "return_ext")
        reward = (
            f"{ret_a.mean():.3f} / {ret_b.mean():.3f} "
            f"({stats.format_p(stats.permutation_p(ret_a, ret_b))})"
        )
        if grasp:
            ta, tb = tail(_toppled(ra), "toppled"), tail(_toppled(rb), "toppled")
            reward += f" | {ta.mean():.3f} / {tb.mean():.3f}"
        diag = " / ".join(f"{np.mean(tail(ra, m)):.3g}" for m in DIAGNOSTICS)
        seeds = lambda x: f"{x.mean():.3f} ({' '.join(f'{v:.2f}' for v in x)})"  # noqa: E731
        lines.append(
            f"| {what} | {seeds(a)} | {seeds(b)} | {a.mean() - b.mean():+.3f} [{lo:+.3f}, "
            f"{hi:+.3f}] | {stats.format_p(stats.permutation_p(a, b))} | {reward} | {diag} | "
            f"{len(ra['episodes'])} / {len(rb['episodes'])} |"
        )
        done.append((what, ra, rb))
    return "\n".join(lines), done


def figure(done, out_png: str, setting: str = "reach_sparse") -> None:
    """One panel per comparison of `table`'s: the run against its baseline (pooled runs as one
    band, over the episodes all of their directories have), success smoothed over 1/25 of the
    episodes."""
    import textwrap

    import matplotlib.pyplot as plt

    cols = 2 if len(done) > 1 else 1
    rows = -(-len(done) // cols)
    fig, axes = plt.subplots(
        rows,
        cols,
        figsize=(6.2 * cols, 2.9 * rows),
        sharey=True,
        squeeze=False,
        constrained_layout=True,
    )
    for ax, (what, ra, rb) in zip(axes.flat, done, strict=False):
        window = max(1, len(ra["episodes"]) // 25)
        n = lambda r: r["data"]["success"].shape[1]  # noqa: E731
        plotting._band(ax, ra["episodes"], ra["data"]["success"], f"run ({n(ra)} seeds)", window)
        plotting._band(
            ax, rb["episodes"], rb["data"]["success"], f"baseline ({n(rb)} seeds)", window
        )
        ax.set_title("\n".join(textwrap.wrap(what, 60)), fontsize=8.5)
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper left")
    for ax in axes.flat[len(done) :]:
        ax.set_visible(False)
    for ax in axes[-1]:
        ax.set_xlabel("episode")
    for ax in axes[:, 0]:
        ax.set_ylabel("success")
    preset, rest = ("paper", setting[6:]) if setting.startswith("paper_") else ("authors", setting)
    obs, task = ("pixels", rest[7:]) if rest.startswith("pixels_") else ("state", rest)
    title = (
        f"{task.replace('_', ' ')}, {obs}, {preset} preset: each ablation against its baseline "
        "(mean +- std over seeds)"
    )
    fig.suptitle(
        "\n".join(textwrap.wrap(title, 70 * cols)),
        fontsize=10,
    )
    fig.savefig(out_png, dpi=110)
    plt.close(fig)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--root", default="results/runs")
    p.add_argument("--setting", default="reach_sparse", choices=SETTINGS)
    p.add_argument("--out", default=None, help="default: results/ablations_<setting>")
    a = p.parse_args(argv)
    out = a.out or f"results/ablations_{a.setting}"
    md, done = table(a.root, a.setting)
    with open(out + ".md", "w") as f:
        f.write(md + "\n")
    if done:
        figure(done, out + ".png", a.setting)
    print(md)


if __name__ == "__main__":
    main()
