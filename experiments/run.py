"""Train: `python -m experiments.run --task reach --algo cacla+cmc --reward sparse --preset fast`.

The flags are generated from the config dataclasses by tyro: the shortcuts below set the common
fields, and every field of the preset's config can be overridden as `--config.<section>.<field>`
(e.g. `--config.cmc.horizon 5`). `--help` lists them all with their docstrings.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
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
    """ddpg | cacla | ddpg+cmc | cacla+cmc: the actor rule and whether CMC runs, a shortcut for
    --config.agent.actor and --config.cmc.enabled / --config.cmc.no-enabled; all: the four as ONE
    program, into OUT/<algo> (default: the preset's, cacla+cmc)."""
    reward: str | None = None
    """dense | sparse | both (both as one program, into OUT/<reward>/) (default: the preset's)."""
    obs: str | None = None
    """pixels | state (default: the preset's, pixels)."""
    seeds: int | None = None
    """Seeds, vmapped in one program (default: the preset's)."""
    episodes: int | None = None
    """Total episodes of the run; with --resume a larger value extends a finished run."""
    out: str = "runs/default"
    """Output directory: config.json, metrics.csv, checkpoints/, plots/."""
    resume: bool = False
    """Continue from the latest checkpoint in --out, with the config in its config.json: a flag
    that would change the run is refused; --episodes (to extend it), --time-limit, --logger,
    --progress, --video, the chunk and checkpoint cadence, and --devices (rows equal to float
    rounding) may change."""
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
    checkpoint: bool = True
    """Write checkpoints (--no-checkpoint: none; metrics.csv still grows chunk by chunk). For a
    run nothing will resume where the replay makes each checkpoint large: 20 pixel runs of a
    100K replay are ~42 GB a checkpoint."""
    sweep: tuple[str, ...] = ()
    """Per-run values as one program: FIELD=V1,V2,... (several make a grid), e.g. `--sweep
    cmc.plan_lr=0.01,0.1,1 agent.noise_std=1,20`; each point writes OUT/<field=value...>/.
    Numbers: cmc.plan_lr, agent.noise_std, cmc.r_star, cmc.decay, cmc.r_int_forget, agent.tau,
    agent.lr_critic, agent.lr_actor, cmc.lr_model; choices: agent.actor (ddpg,cacla), cmc.enabled
    (true,false), env.reward, and agent.algo (ddpg,...,cacla+cmc: both at once, OUT/<algo>/)."""


def resolve(args: Args) -> C.Config:
    """Apply the shortcut flags on top of the (possibly overridden) preset config."""
    env, train = {}, {}
    if args.task is not None:
        env["task"] = args.task
    if args.reward is not None and args.reward != "both":
        env["reward"] = args.reward
    if args.obs is not None:
        env["obs"] = args.obs
    if args.seeds is not None:
        train["seeds"] = args.seeds
    if args.episodes is not None:
        train["episodes"] = args.episodes
    cfg = C.replace(args.config, env=env, train=train)
    return cfg if args.algo in (None, "all") else C.with_algo(cfg, args.algo)


def _preset_flag(argv: list[str]) -> str | None:
    """The --preset passed on the command line (None when none was)."""
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--preset", default=None)
    return pre.parse_known_args(argv)[0].preset


def parse(argv: list[str], base: C.Config | None = None) -> Args:
    """The flags on top of `base` (default: the --preset's config)."""
    name = _preset_flag(argv) or "fast"
    try:
        base = C.preset(name) if base is None else base
    except C.ConfigError as e:
        raise SystemExit(f"error: {e}") from None
    return tyro.cli(Args, args=argv, default=Args(config=base, preset=name))


def _saved_config_path(args: Args) -> str | None:
    """The config.json of the run (or sweep) that --resume continues (None when none yet)."""
    path = os.path.join(args.out, "config.json")
    return path if os.path.exists(path) else None


def resume_config(argv: list[str], args: Args) -> C.Config:
    """The config a --resume asks for: the run's config.json with only the flags passed on top,
    so that a default (the preset's included) never counts as a change; runner.run then refuses
    any change outside runner.RESUMABLE_FIELDS. A --preset passed is a change wherever its config
    differs from the run's: that is refused here, naming the preset; otherwise it changes
    nothing (the preset's episodes included: only --episodes extends a run)."""
    path = _saved_config_path(args)
    if path is None:
        return resolve(args)
    saved = runner.load_config(path)
    flags = resolve(parse(argv, base=saved))
    preset = _preset_flag(argv)
    if preset is None:
        return flags
    given = resolve(args)
    flagged = {f for f, _, _ in runner.config_diff(saved, flags)}
    by_preset = [
        f"{f} {a!r} -> {b!r}"
        for f, a, b in runner.config_diff(saved, given)
        if f not in flagged and f not in runner.RESUMABLE_FIELDS
    ]
    if by_preset:
        raise runner.RunError(
            f"--resume: --preset {preset} changes {len(by_preset)} field(s) of the run in {path} "
            f"(the run's value -> the preset's): {', '.join(by_preset)}; drop --preset or start "
            "a new run"
        )
    return flags


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    args = parse(argv)
    try:
        cfg = resume_config(argv, args) if args.resume else resolve(args)
        kw = dict(
            resume=args.resume,
            overwrite=args.overwrite,
            logger=args.logger,
            progress=args.progress,
            devices=args.devices,
            time_limit_s=args.time_limit,
            checkpoint=args.checkpoint,
        )
        specs = list(args.sweep)
        if args.algo == "all":
            specs.append("agent.algo=" + ",".join(C.ALGOS))
        if args.reward == "both":
            specs.append("env.reward=" + ",".join(C.REWARDS))
        if specs:
            kw["sweep"] = runner.parse_sweep(specs)
        summary = runner.run(cfg, args.out, **kw)
        print(f"done: {summary['episodes']} episodes in {summary['wall_s']:.1f} s -> {args.out}")
        if args.video and not specs:
            print("video:", runner.rollout_video(cfg, args.out, args.video))
    except (C.ConfigError, runner.RunError) as e:
        raise SystemExit(f"error: {e}") from None


if __name__ == "__main__":
    main()
