"""Train: `python -m experiments.run --task reach --algo cacla+cmc --reward sparse --preset fast`.

The flags are generated from the config dataclasses by tyro: the shortcuts below set the common
fields, and every field of the preset's config can be overridden as `--config.<section>.<field>`
(e.g. `--config.cmc.horizon 5`). `--help` lists them all with their docstrings.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from typing import Literal

import tyro

from cmc_jax import config as C
from cmc_jax import runner


@dataclasses.dataclass(frozen=True)
class Args:
    config: C.Config
    """The full config; its defaults come from --preset."""
    preset: str = "fast"
    """paper | authors | fast | ci: the config every other flag starts from (paper: the paper's
    text, 15 + 10 updates per step; authors: the authors' public code, learning once per
    episode; see cmc_jax/config.py)."""
    task: str | None = None
    """reach | grasp | playground:<EnvName> (a Playground env, --obs state) (default: reach)."""
    algo: str | None = None
    """ddpg | cacla | ddpg+cmc | cacla+cmc | all (the four one after another, into OUT/<algo>)."""
    reward: str | None = None
    """dense | sparse (default: the preset's, sparse)."""
    obs: str | None = None
    """pixels | state (default: the preset's, pixels)."""
    seeds: int | None = None
    """Seeds, vmapped in one program (default: the preset's)."""
    episodes: int | None = None
    """Total episodes of the run; with --resume a larger value extends a finished run."""
    out: str = "runs/default"
    """Output directory: config.json, metrics.csv, checkpoints/, plots/."""
    resume: bool = False
    """Continue from the latest checkpoint in --out."""
    overwrite: bool = False
    """Delete a non-empty --out first (without it such a directory is refused)."""
    logger: Literal["csv", "tensorboard", "wandb"] = "csv"
    """csv (always written) | tensorboard (+ OUT/tb) | wandb (+ offline run in OUT/wandb)."""
    video: str | None = None
    """After training, save a GIF of the trained policy (seed 0) to this path."""
    progress: bool = True
    """Show the progress bar."""
    devices: int | None = None
    """Local devices to split the seeds over (default: all that divide --seeds)."""
    time_limit: float | None = None
    """Seconds after which the run stops at a chunk boundary, checkpointed (--resume goes on)."""
    sweep: tuple[str, ...] = ()
    """Per-run values as one program: FIELD=V1,V2,... (several make a grid), e.g. `--sweep
    cmc.plan_lr=0.01,0.1,1 agent.noise_std=1,20`; each point writes OUT/<field=value...>/.
    Fields: cmc.plan_lr, agent.noise_std, cmc.r_star, cmc.decay, cmc.r_int_forget."""


def resolve(args: Args) -> C.Config:
    """Apply the shortcut flags on top of the (possibly overridden) preset config."""
    env, agent, train = {}, {}, {}
    if args.task is not None:
        env["task"] = args.task
    if args.reward is not None:
        env["reward"] = args.reward
    if args.obs is not None:
        env["obs"] = args.obs
    if args.algo is not None and args.algo != "all":
        agent["algo"] = args.algo
    if args.seeds is not None:
        train["seeds"] = args.seeds
    if args.episodes is not None:
        train["episodes"] = args.episodes
    return C.replace(args.config, env=env, agent=agent, train=train)


def parse(argv: list[str]) -> Args:
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--preset", default="fast")
    known, _ = pre.parse_known_args(argv)
    try:
        base = C.preset(known.preset)
    except C.ConfigError as e:
        raise SystemExit(f"error: {e}") from None
    return tyro.cli(Args, args=argv, default=Args(config=base, preset=known.preset))


def main(argv: list[str] | None = None) -> None:
    args = parse(sys.argv[1:] if argv is None else argv)
    try:
        cfg = resolve(args)
        kw = dict(
            resume=args.resume,
            overwrite=args.overwrite,
            logger=args.logger,
            progress=args.progress,
            devices=args.devices,
            time_limit_s=args.time_limit,
        )
        if args.sweep:
            kw["sweep"] = runner.parse_sweep(args.sweep)
        if args.algo == "all":
            runner.run_all(cfg, args.out, C.ALGOS, **kw)
        else:
            summary = runner.run(cfg, args.out, **kw)
            print(
                f"done: {summary['episodes']} episodes in {summary['wall_s']:.1f} s -> {args.out}"
            )
            if args.video:
                print("video:", runner.rollout_video(cfg, args.out, args.video))
    except (C.ConfigError, runner.RunError) as e:
        raise SystemExit(f"error: {e}") from None


if __name__ == "__main__":
    main()
