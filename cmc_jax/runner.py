"""The host loop: runs the jitted episode program chunk by chunk, logs, checkpoints, plots.

Note that this module is NOT pure: it owns files, the progress bar and the wall clock. Everything
it calls on the device is the pure program of `cmc_jax.train`.
"""

from __future__ import annotations

import csv
import dataclasses
import glob
import itertools
import json
import math
import os
import shutil
import time
from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from tqdm.auto import tqdm

from cmc_jax import networks, replay, runs, train
from cmc_jax.checkpoint import Checkpointer
from cmc_jax.cmc import planner
from cmc_jax.config import (
    AgentConfig,
    CMCConfig,
    Config,
    EnvConfig,
    TrainConfig,
    algo_fields,
    algo_name,
    image_shape,
)
from cmc_jax.config import replace as replace_config
from cmc_jax.envs import grasp


class RunError(RuntimeError):
    """A run that cannot start or must stop (non-empty output dir, NaN in a loss, ...)."""


def config_to_dict(cfg: Config) -> dict:
    return dataclasses.asdict(cfg)


# What a config.json written before a field existed ran with, where that differs from today's
# default: such a run is read back (resumed, labelled, plotted) as what it was.
LEGACY_DEFAULTS = {
    # conv_pack came with 1 as its default (the plain convs), before 'auto'
    # conv_s2d came with 'auto' (2026-12-23): the runs before computed without it;
    # act_conv_form (2026-12-24): the runs before acted with the learning encoder's form;
    # conv_form (2026-12-24): the runs before learned with XLA's convs
    "agent": {
        "target_update": "per_gradient_step",
        "conv_pack": 1,
        "conv_s2d": False,
        "act_conv_form": "encoder",
        "conv_form": "xla",
    },
    "cmc": {"plan_units": "normalised", "r_int_forget": 1.0},
}


def config_from_dict(d: dict) -> Config:
    sections = {name: dict(d[name]) for name in ("env", "agent", "cmc", "train")}
    # Before agent.actor and cmc.enabled, one field `agent.algo` ("cacla+cmc") held both.
    if "algo" in sections["agent"]:
        for name, fields in algo_fields(sections["agent"].pop("algo")).items():
            sections[name] = {**fields, **sections[name]}

    def build(cls, section):
        values = sections[section]
        fields = {f.name: f for f in dataclasses.fields(cls)}
        kw = {k: v for k, v in LEGACY_DEFAULTS.get(section, {}).items() if k not in values}
        kw.update(
            {k: tuple(v) if isinstance(v, list) else v for k, v in values.items() if k in fields}
        )
        return cls(**kw)

    return Config(
        env=build(EnvConfig, "env"),
        agent=build(AgentConfig, "agent"),
        cmc=build(CMCConfig, "cmc"),
        train=build(TrainConfig, "train"),
    )


def load_config(path: str) -> Config:
    with open(path) as f:
        return config_from_dict(json.load(f))


# The fields a resume may change; every other field, one added tomorrow included, must be the
# run's. None of these enters the jitted program (train.make_program reads env, agent and cmc only)
# or the state restored from the checkpoint, so the resumed run still writes the rows of an
# uninterrupted one.
RESUMABLE_FIELDS = frozenset(
    {
        # The run's total: a larger one extends the run from its last checkpoint.
        "train.episodes",
        # Episodes between two logs; each episode is its own jitted call, so only the cadence of
        # metrics.csv (and where --time-limit can stop) moves.
        "train.episodes_per_chunk",
        # When the host saves and how many saves it keeps: a save reads the state, never changes
        # it, and a resume from any checkpoint gives the same rows.
        "train.checkpoint_every",
        "train.keep_checkpoints",
        # Host threads stepping grasp's worlds (impl 'mujoco'): the same rows for every count.
        "env.physics_threads",
    }
)


def config_diff(saved: Any, given: Any, prefix: str = "") -> list[tuple[str, Any, Any]]:
    """(dotted field, saved value, given value) of every leaf field where two configs differ,
    read from the dataclasses themselves, so that a field added to a section is compared too."""
    if dataclasses.is_dataclass(saved) and type(saved) is type(given):
        return [
            d
            for f in dataclasses.fields(saved)
            for d in config_diff(
                getattr(saved, f.name), getattr(given, f.name), prefix + f.name + "."
            )
        ]
    return [] if saved == given else [(prefix.rstrip("."), saved, given)]


def _auto_means_saved(field: str, saved: Any, given: Any, given_cfg: Config) -> bool:
    """A given 'auto' where the run saved the value it resolves to on this device: the same
    program, so the same run. Studies and reproductions rebuild their config from the preset, so
    a run begun before 'auto' became a field's default (a bool plan_unroll; float32 convs,
    conv_pack 1; no conv_s2d) meets 'auto' on its resume. Where 'auto' resolves otherwise (a run
    of a CPU resumed on a GPU) the resume is refused, as any change is."""
    if given != "auto":
        return False
    if field == "cmc.plan_unroll":
        return planner.resolve_unroll(given) == saved
    if field == "agent.conv_s2d":
        return networks.s2d_setting(given_cfg.agent) == saved
    if field == "agent.conv_form":
        return networks.conv_form_setting(given_cfg.agent) == saved
    if field == "agent.act_conv_form":  # a form, or 'encoder': each resolved here
        saved_agent = dataclasses.replace(given_cfg.agent, act_conv_form=saved)
        return networks.act_form_setting(given_cfg.agent) == networks.act_form_setting(saved_agent)
    if field in ("agent.compute_dtype", "agent.conv_pack"):
        dtype, pack = networks.conv_settings(given_cfg.agent, image_shape(given_cfg.env))
        return {"agent.compute_dtype": dtype, "agent.conv_pack": pack}[field] == saved
    return False


def check_resume(saved: Config, given: Config, cfg_path: str) -> None:
    """Refuse a resume that would change the run: outside RESUMABLE_FIELDS, `given` must be the
    config the run started with (the one in cfg_path), but for an 'auto' that resolves here to
    the saved value (`_auto_means_saved`)."""
    changed = [
        d
        for d in config_diff(saved, given)
        if d[0] not in RESUMABLE_FIELDS and not _auto_means_saved(*d, given)
    ]
    if changed:
        what = "; ".join(f"{f} is {a!r} in {cfg_path} but {b!r} was given" for f, a, b in changed)
        flags = "the flag" if len(changed) == 1 else "the flags"
        raise RunError(f"--resume: {what}; drop {flags} or start a new run")


LOGGERS = ("csv", "tensorboard", "wandb")


class _Loggers:
    """metrics.csv always; with logger="tensorboard" or "wandb" also seed 0's metrics, per episode.

    TensorBoard event files go to out/tb (tensorboardX). Weights & Biases runs offline, so that a
    run never needs a network: it writes out/wandb/offline-run-*, which `wandb sync` uploads later.
    Both come with the ecosystem extra.
    """

    def __init__(self, out: str, rows_kept: list[dict], logger: str, metric_names: Sequence[str]):
        if logger not in LOGGERS:
            raise RunError(f"unknown logger {logger!r}; choose one of {LOGGERS}")
        self.path = os.path.join(out, "metrics.csv")
        self.metric_names = tuple(metric_names)
        self.columns = ("episode", "seed", *self.metric_names, "wall_s")
        with open(self.path, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=self.columns)
            w.writeheader()
            w.writerows(rows_kept)
        self.tb = self.wandb = None
        if logger == "tensorboard":
            try:
                from tensorboardX import SummaryWriter
            except ImportError as e:
                raise RunError(
                    "--logger tensorboard needs tensorboardX: pip install -e '.[ecosystem]'"
                ) from e
            self.tb = SummaryWriter(os.path.join(out, "tb"))
        elif logger == "wandb":
            try:
                import wandb
            except ImportError as e:
                raise RunError("--logger wandb needs wandb: pip install -e '.[ecosystem]'") from e
            # run() has just written the resolved config there: the run records exactly that.
            with open(os.path.join(out, "config.json")) as f:
                config = json.load(f)
            self.wandb = wandb.init(
                mode="offline",
                dir=out,
                project="cmc_jax",
                name=os.path.basename(os.path.normpath(out)),
                config=config,
                # No console capture: it would wrap the progress bar's output, and metrics.csv
                # already holds everything printed.
                settings=wandb.Settings(silent=True, console="off"),
            )

    def write(self, rows: list[dict]) -> None:
        with open(self.path, "a", newline="") as f:
            csv.DictWriter(f, fieldnames=self.columns).writerows(rows)
            f.flush()
            os.fsync(f.fileno())
        for row in rows:
            if int(row["seed"]) != 0:
                continue
            episode = int(row["episode"])
            scalars = {f"seed0/{k}": float(row[k]) for k in self.metric_names}
            if self.tb is not None:
                for k, v in scalars.items():
                    self.tb.add_scalar(k, v, episode)
            if self.wandb is not None:
                self.wandb.log(scalars, step=episode)
        if self.tb is not None:
            self.tb.flush()

    def close(self) -> None:
        if self.tb is not None:
            self.tb.close()
        if self.wandb is not None:
            import wandb

            self.wandb.finish()
            # finish() returns before wandb's service has flushed the run's record file (seen on
            # a loaded CPU); teardown waits for the service to exit, so the offline run is
            # complete on disk, ready for `wandb sync`, when run() returns.
            wandb.teardown()


def _check_finite(
    metrics: dict[str, np.ndarray],
    names: Sequence[str],
    first_episode: int,
    checkpoint: bool,
    variants: Sequence[str] = ("",),
) -> None:
    """Stop on the first NaN/inf of the metrics `names` (the losses), naming the loss, the
    episode, the seed (and the sweep's variant: runs are variant-major, `variants` names them)."""
    for name in names:
        vals = metrics[name]  # [episodes, runs]
        bad = ~np.isfinite(vals)
        if bad.any():
            ep, run_index = np.argwhere(bad)[0]
            seeds = vals.shape[1] // len(variants)
            seed = run_index % seeds
            where = f" of variant {variants[run_index // seeds]}" if variants[0] else ""
            kept = (
                "the last good checkpoint is kept: resume with --resume after fixing the cause "
                "(e.g. lower learning rates)"
                if checkpoint
                else "this run writes no checkpoints (--no-checkpoint), so metrics.csv up to the "
                "previous chunk is all that is kept"
            )
            raise RunError(
                f"non-finite {name} ({vals[ep, run_index]}) at episode {first_episode + ep + 1}, "
                f"seed {seed}{where}; {kept}"
            )


def _check_outputs_exist(loggers: Sequence[_Loggers], ckpt_dir: str | None, episode: int) -> None:
    """RunError naming the files and folders that went away while the run was going (its
    directory moved or deleted by hand, say), before a write would recreate half of it or orbax
    would fail with a message that names neither. ckpt_dir: the checkpoints folder once written."""
    gone = [lg.path for lg in loggers if not os.path.exists(lg.path)]
    if ckpt_dir is not None and not os.path.isdir(ckpt_dir):
        gone.append(ckpt_dir)
    if gone:
        raise RunError(
            f"at episode {episode}: {', '.join(gone)} {'is' if len(gone) == 1 else 'are'} gone: "
            "the run's output was moved or deleted while it ran. Nothing more was written; put "
            "the directory back and --resume (from its last checkpoint), or start again in a "
            "new --out"
        )


def device_memory_limit() -> int | None:
    """Bytes the first local device lets XLA allocate (memory_stats' bytes_limit), None where it
    reports none (a CPU)."""
    return (jax.local_devices()[0].memory_stats() or {}).get("bytes_limit")


def check_replays_fit(program: train.Program, runs_n: int, devices: int = 1) -> None:
    """Raise RunError where the runs' replays alone would take more than 90% of a device's
    memory (device_memory_limit; nothing checked where it is unknown): said before anything is
    allocated, instead of XLA's out-of-memory error inside the first episode. A pixel replay is
    a frame a transition (reach: 21 KB, 2.1 GB at 100K), and a sweep holds one a run."""
    limit = device_memory_limit()
    if not limit:
        return
    a = program.cfg.agent
    spec = program.obs_spec
    one = jax.eval_shape(
        lambda: replay.init(a.replay_capacity, spec.shape, spec.dtype, program.env.action_size)
    )
    per_run = sum(x.size * x.dtype.itemsize for x in jax.tree.leaves(one))
    need = per_run * math.ceil(runs_n / devices)
    if need > 0.9 * limit:
        each = per_run / a.replay_capacity
        raise RunError(
            f"{runs_n} runs' replays need {need / 2**30:.1f} GiB a device ({per_run / 2**30:.2f} "
            f"GiB a run: agent.replay_capacity {a.replay_capacity} x {each:.0f} bytes a "
            f"transition), over 90% of the device's {limit / 2**30:.1f} GiB: lower "
            "agent.replay_capacity, or run fewer runs in one program"
        )


def num_devices(seeds: int, requested: int | None, one_only: str | None = None) -> int:
    """How many local devices a run of `seeds` seeds is split over; `one_only` (what needs it):
    one device whatever the machine has, and an error for --devices above 1. (MuJoCo Warp's
    render context lives on one device, and its buffers are not safe for two devices' calls.)"""
    available = jax.local_device_count()
    if one_only and requested not in (None, 1):
        raise RunError(f"--devices {requested}: {one_only} draws on one device; pass --devices 1")
    if one_only:
        return 1
    if requested is None:
        return math.gcd(seeds, available)
    if not 1 <= requested <= available:
        raise RunError(f"--devices {requested}: this machine has {available} local device(s)")
    if seeds % requested:
        raise RunError(f"--devices {requested} must divide --seeds {seeds}")
    return requested


def prepare_out_dir(out: str, resume: bool, overwrite: bool) -> None:
    if os.path.isdir(out) and os.listdir(out) and not resume:
        if not overwrite:
            raise RunError(
                f"output directory {out!r} is not empty; pass --resume to continue the run in it, "
                "--overwrite to replace it, or choose another --out"
            )
        shutil.rmtree(out)
    os.makedirs(os.path.join(out, "plots"), exist_ok=True)


ALGO_SHORTCUT = "agent.algo"
"""The sweep field that names (agent.actor, cmc.enabled) pairs by config.ALGOS ("ddpg", ...,
"cacla+cmc"): its points' directories are those names, as the paper's four runs are laid out."""


def parse_sweep(specs: Sequence[str]) -> dict[str, tuple]:
    """`["cmc.plan_lr=0.01,0.1,1", "cmc.enabled=true,false"]` -> {"cmc.plan_lr": (0.01, 0.1,
    1.0), "cmc.enabled": (True, False)}, checked against train.SWEEPABLE (numbers),
    train.CHOICES (named choices, a bool as true/false; "agent.algo=ddpg,cacla+cmc" sets the
    actor rule and CMC switch together) and train.SEED_FIELD (base seeds, integers)."""
    sweep: dict[str, tuple] = {}
    for spec in specs:
        field, sep, values = spec.partition("=")
        field = field.strip().removeprefix("config.").replace("-", "_")
        if not sep or not values:
            raise RunError(f"--sweep {spec!r}: write FIELD=V1,V2,... e.g. cmc.plan_lr=0.01,0.1")
        if field in sweep:
            raise RunError(f"--sweep names {field!r} twice")
        items = tuple(v.strip() for v in values.split(","))
        if field == train.SEED_FIELD:
            if not all(v.isdigit() for v in items):
                raise RunError(f"--sweep {spec!r}: base seeds are integers >= 0")
            sweep[field] = tuple(int(v) for v in items)
            continue
        if field in train.CHOICES:
            spelled = {_spelling(c): c for c in train.CHOICES[field]}
            bad = [v for v in items if v.lower() not in spelled]
            if bad:
                raise RunError(f"--sweep {spec!r}: {bad} not among {tuple(spelled)}")
            sweep[field] = tuple(spelled[v.lower()] for v in items)
            continue
        if field not in train.SWEEPABLE:
            per_run = sorted(train.SWEEPABLE) + sorted(train.CHOICES) + [train.SEED_FIELD]
            raise RunError(
                f"--sweep {spec!r}: {field!r} cannot vary inside one program; per-run fields are "
                f"{per_run}"
            )
        try:
            sweep[field] = tuple(float(v) for v in items)
        except ValueError:
            raise RunError(f"--sweep {spec!r}: the values must be numbers") from None
    if ALGO_SHORTCUT in sweep and ("agent.actor" in sweep or "cmc.enabled" in sweep):
        raise RunError(
            f"--sweep: {ALGO_SHORTCUT} sets agent.actor and cmc.enabled; sweep either the "
            "shortcut or the fields"
        )
    return sweep


def _spelling(value: Any) -> str:
    """How a value is written in --sweep and in a point's directory name: a bool as true/false
    (as sweep.json writes it), a number by %g."""
    if isinstance(value, bool):
        return str(value).lower()
    return value if isinstance(value, str) else format(value, "g")


def sweep_variants(cfg: Config, sweep: dict[str, tuple]) -> list[tuple[str, Config]]:
    """(name, config) of every point of the sweep's grid, in the order of the runs axis. The name
    is the point's directory under the sweep's: a named choice by its value, a bool or a number
    as field=value, nested in the sweep's order ("sparse/cacla+cmc/plan_lr=0.01",
    "ddpg/enabled=false"). No sweep: one unnamed point."""
    if not sweep:
        return [("", cfg)]
    variants = []
    for values in itertools.product(*sweep.values()):
        over: dict[str, dict] = {}
        parts = []
        for field, v in zip(sweep, values, strict=True):
            section, name = field.split(".")
            fields = algo_fields(v) if field == ALGO_SHORTCUT else {section: {name: v}}
            for s, kv in fields.items():
                over.setdefault(s, {}).update(kv)
            parts.append(v if isinstance(v, str) else f"{name}={_spelling(v)}")
        variants.append((os.path.join(*parts), replace_config(cfg, **over)))
    return variants


def is_mixed(sweep: dict[str, tuple] | None) -> bool:
    """Whether the sweep's runs differ in a choice (train.Program.mixed)."""
    return any(f in train.CHOICES and len(v) > 1 for f, v in (sweep or {}).items())


def run(
    cfg: Config,
    out: str,
    *,
    resume: bool = False,
    overwrite: bool = False,
    logger: str = "csv",
    progress: bool = True,
    plot: bool = True,
    devices: int | None = None,
    time_limit_s: float | None = None,
    checkpoint: bool = True,
    sweep: dict[str, tuple[float, ...]] | None = None,
) -> dict[str, Any]:
    """Train cfg.train.seeds seeds for cfg.train.episodes episodes into `out`; returns a summary.

    `devices`: local devices the runs axis is split over (None: as many as divide the runs).
    `time_limit_s`: stop at the last chunk boundary before this many seconds (predicted from the
    chunk just run; the first chunk, with the compile, always runs), with a checkpoint,
    so that `resume=True` continues (for machines lent by the command, as our GPU is).
    `resume=True` continues the run in `out`; cfg must then be its config.json but for
    RESUMABLE_FIELDS (RunError otherwise, before anything is written).
    `checkpoint=False` writes none (metrics.csv still grows chunk by chunk): for a last run that
    nothing will resume, where the replay would make each checkpoint gigabytes.
    `sweep` ({"cmc.plan_lr": (0.01, 0.1), "agent.algo": ("ddpg", "cacla+cmc")}: fields of
    train.SWEEPABLE and train.CHOICES, as parse_sweep returns them): every point of the grid runs
    its seeds inside the same program, one runs axis of points x seeds; each point writes
    out/<name>/ (config.json with its values, metrics.csv, plots/) as a run alone would, and the
    sweep's checkpoints and out/sweep.json sit in out.
    """
    cfg_path = os.path.join(out, "config.json")
    sweep_path = os.path.join(out, "sweep.json")
    if resume and os.path.exists(cfg_path):
        check_resume(load_config(cfg_path), cfg, cfg_path)
        _check_resume_convs(out, cfg)
        if os.path.exists(sweep_path):
            with open(sweep_path) as f:
                saved_sweep = {k: tuple(v) for k, v in json.load(f)["sweep"].items()}
            if sweep and dict(sweep) != saved_sweep:
                raise RunError(
                    f"--resume: the sweep is {saved_sweep} in {sweep_path} but {dict(sweep)} was "
                    "given; drop --sweep or start a new run"
                )
            sweep = saved_sweep
        if not os.path.isdir(os.path.join(out, "checkpoints")):
            raise RunError(
                f"--resume: {out!r} has no checkpoints/ (a run with --no-checkpoint); it cannot "
                "go on: start a new run in another --out (its metrics.csv stays as it is)"
            )
    prepare_out_dir(out, resume, overwrite)
    with open(cfg_path, "w") as f:
        json.dump(config_to_dict(cfg), f, indent=2)
    variants = sweep_variants(cfg, sweep or {})
    if sweep:
        with open(sweep_path, "w") as f:
            json.dump({"sweep": sweep, "variants": [n for n, _ in variants]}, f, indent=2)
    device = jax.devices()[0]
    # A sweep whose choices take one value each compiles that value's program: the base cfg may
    # hold another (a `--sweep agent.algo=ddpg` on a cacla+cmc base must run DDPG).
    mixed = is_mixed(sweep)
    tc = cfg.train
    seeds, num_runs = tc.seeds, tc.seeds * len(variants)
    on_device = cfg.env.renderer == "warp" and cfg.env.obs == "pixels"
    n_dev = num_devices(num_runs, devices, one_only="renderer 'warp'" if on_device else None)
    # each device's program steps its share of the runs (one run a device: XLA's conv form)
    program_cfg = program_config(
        cfg if mixed else variants[0][1], num_runs // n_dev, device.platform
    )
    info = run_info(cfg, program_cfg, device)
    dirs = []
    for name, vcfg in variants:
        vdir = os.path.join(out, name) if name else out
        os.makedirs(os.path.join(vdir, "plots"), exist_ok=True)
        if name:
            with open(os.path.join(vdir, "config.json"), "w") as f:
                json.dump(config_to_dict(vcfg), f, indent=2)
        with open(os.path.join(vdir, "run_info.json"), "w") as f:
            json.dump({**info, "sweep": sweep_path if name else None}, f)
        dirs.append(vdir)

    program = train.make_program(program_cfg, mixed=mixed, worlds=num_runs)
    episode_fn = runs.episode_fn(program, n_dev, tc.seed_axis)
    hp = None
    if sweep:
        per_variant = [train.run_params(v) for _, v in variants]
        hp = jax.tree.map(lambda *xs: jnp.stack(xs), *per_variant)
    bases = [v.train.seed for _, v in variants] if train.SEED_FIELD in (sweep or {}) else None
    check_replays_fit(program, num_runs, n_dev)
    state = runs.init_seeds(program, tc.seed, seeds, run_params=hp, variant_seeds=bases)
    state = runs.place(state, n_dev)
    # A restored state comes committed to its device(s); commit a fresh one too, so that both
    # are one jit cache entry (else a resume compiles the episode again, in memory and on disk).
    state = jax.device_put(state, jax.tree.map(lambda x: x.sharding, state))
    # No checkpoints/ folder for a run that writes none and resumes none.
    ckpt = (
        Checkpointer(os.path.join(out, "checkpoints"), keep=tc.keep_checkpoints)
        if checkpoint or resume
        else None
    )

    done, wall0 = 0, 0.0
    kept: list[list[dict]] = [[] for _ in dirs]
    if resume:
        from cmc_jax import plotting  # reads metrics.csv or its .gz (matplotlib: loaded lazily)

        latest = ckpt.latest()
        if latest is not None:
            state = ckpt.restore(latest, state)
            done = latest
        kept = [[r for r in plotting.read_rows(d) or [] if int(r["episode"]) <= done] for d in dirs]
        if kept[0]:
            wall0 = float(kept[0][-1]["wall_s"])
    metric_names = program.metric_names
    losses = (*program.loss_names, "model_error")  # what the NaN guard checks
    loggers = [_Loggers(d, rows, logger, metric_names) for d, rows in zip(dirs, kept, strict=True)]

    t_start = time.perf_counter()
    bar = tqdm(total=tc.episodes, initial=done, disable=not progress, unit="ep", dynamic_ncols=True)
    if progress:
        for line in _first_lines(cfg, num_runs, device, sweep):
            bar.write(line)
        bar.set_postfix_str("compiling the episode program")
    steps_total, last_ckpt, compiled = 0.0, done, False
    try:
        while done < tc.episodes:
            t_chunk = time.perf_counter()
            n = min(tc.episodes_per_chunk, tc.episodes - done)
            chunk = []
            for _ in range(n):
                state, m = episode_fn(state)
                chunk.append(m)
                if progress:  # the bar moves (and estimates) episode by episode
                    jax.block_until_ready(m)
                    if not compiled:  # the first episode of this process
                        bar.set_postfix_str("compiled; metrics at the end of each chunk")
                        compiled = True
                    bar.update(1)
            chunk = jax.device_get(chunk)
            metrics = {k: np.stack([c[k] for c in chunk]) for k in metric_names}
            _check_finite(metrics, losses, done, checkpoint, [name for name, _ in variants])
            written = ckpt is not None and last_ckpt > 0  # orbax makes its folder at a save
            _check_outputs_exist(loggers, ckpt.directory if written else None, done + n)
            wall = wall0 + time.perf_counter() - t_start
            for v, lg in enumerate(loggers):
                lg.write(
                    [
                        {
                            "episode": done + e + 1,
                            "seed": s,
                            **{k: float(metrics[k][e, v * seeds + s]) for k in metric_names},
                            "wall_s": round(wall, 3),
                        }
                        for e in range(n)
                        for s in range(seeds)
                    ]
                )
            done += n
            steps_total += float(metrics["env_steps"].sum())
            bar.set_postfix(
                steps_s=f"{steps_total / max(time.perf_counter() - t_start, 1e-9):.0f}",
                success=f"{metrics['success'][-min(n, 10) :].mean():.2f}",
                ret=f"{metrics['return_ext'][-1].mean():.2f}",
            )
            # Stop where the next chunk, if it takes as long as this one, would end past the
            # limit: a run side by side with others on one GPU can take minutes a chunk.
            now = time.perf_counter()
            out_of_time = time_limit_s is not None and (
                now - t_start + (now - t_chunk) > time_limit_s
            )
            due = done - last_ckpt >= tc.checkpoint_every or done == tc.episodes or out_of_time
            if checkpoint and due:
                # here too: orbax would make the folder afresh where the run's directory was
                _check_outputs_exist(loggers, ckpt.directory if last_ckpt > 0 else None, done)
                ckpt.save(done, state)
                last_ckpt = done
            if out_of_time:
                break
    finally:
        bar.close()
        for lg in loggers:
            lg.close()
        if ckpt is not None:
            ckpt.close()

    summary = {"episodes": done, "wall_s": wall0 + time.perf_counter() - t_start, "out": out}
    if plot:
        from cmc_jax import plotting

        names = [name for name, _ in variants] if sweep else None
        # The planner's share beside the model error, where some run used CMC.
        extra = ("planner_fraction",) if program.with_cmc else ()
        plotting.learning_curves(
            dirs, os.path.join(out, "plots", "learning_curve.png"), labels=names, extra=extra
        )
    return summary


def run_info(cfg: Config, program_cfg: Config, device: Any) -> dict:
    """run_info.json's settings: the device, jax, and what each 'auto' resolved to on it, which
    is what the run computes with (`program_cfg`: the config of the program its runs share).
    Where a conv form is 'pallas', `pallas` holds pallas_conv's tracing settings (PAIR,
    FUSED_BIAS, ...: module settings, not config fields, whose defaults have changed), so
    that two runs' rows can be told apart at bf16 rounding."""
    platform = device.platform
    info = {"device": getattr(device, "device_kind", platform), "jax": jax.__version__}
    convs = _convs(cfg, platform)  # 'auto' resolved here: what this run computes with
    if convs:
        info["convs"] = dict(zip(("compute_dtype", "conv_pack"), convs, strict=True))
    # what 'auto' resolved to (no resume check: the plan differs from the loops' only at float
    # rounding, as a CPU's arithmetic differs from a GPU's; the convs' 'auto' changes the network)
    info["plan_unroll"] = planner.resolve_unroll(cfg.cmc.plan_unroll, platform)
    if cfg.env.impl == "mujoco":  # (the same rows for every count)
        info["physics_threads"] = grasp.physics_threads_setting(cfg.env.physics_threads, platform)
    info["phase_inputs"] = train.phase_inputs_setting(program_cfg.agent, platform)
    if convs:  # the same: the space-to-depth forms are the same network to float rounding
        info["conv_s2d"] = networks.s2d_setting(cfg.agent, platform)
        info["conv_form"] = networks.conv_form_setting(program_cfg.agent, platform)
        info["act_conv_form"] = networks.act_form_setting(program_cfg.agent, platform)
        if "pallas" in (info["conv_form"], info["act_conv_form"]):
            from cmc_jax import pallas_conv  # (Pallas only for the runs that ask for it)

            info["pallas"] = pallas_conv.settings()
    return info


def _check_resume_convs(out: str, cfg: Config) -> None:
    """RunError if 'auto' resolves here to other convs than the run computed with (its
    run_info.json's `convs`: a run begun on a GPU, resumed on a CPU): a resumed run must write
    the rows of an uninterrupted one."""
    # a run's own, or (a sweep) its first point's: every point runs in the one program
    paths = [os.path.join(out, "run_info.json")]
    paths += sorted(glob.glob(os.path.join(out, "*", "run_info.json")))
    path = next((p for p in paths if os.path.exists(p)), None)
    if path is None:
        return
    with open(path) as f:
        saved = json.load(f).get("convs")
    now = _convs(cfg, jax.devices()[0].platform)
    if saved and now and (saved["compute_dtype"], saved["conv_pack"]) != now:
        raise RunError(
            f"--resume: the run computed with {saved['compute_dtype']} convs, conv_pack "
            f"{saved['conv_pack']} ({path}), but 'auto' resolves to {now[0]}, {now[1]} on this "
            "device; resume it on the kind of device it began on"
        )


def program_config(cfg: Config, runs: int, platform: str) -> Config:
    """The config whose program `runs` runs share on one device of `platform` (a split over
    devices gives each its share): cfg, but for an 'auto' agent.conv_form that resolves otherwise
    for this many runs (networks.conv_form_setting: one run alone learns in XLA's form), which is
    named. config.json keeps 'auto', and a resume has the same runs, so it builds the same
    program (on as many devices: on another count its form may differ, at float rounding)."""
    form = networks.conv_form_setting(cfg.agent, platform, runs)
    if form == networks.conv_form_setting(cfg.agent, platform):
        return cfg  # the same program, and the same entry of make_program's cache
    return replace_config(cfg, agent={"conv_form": form})


def _convs(cfg: Config, platform: str) -> tuple[str, int] | None:
    """A pixel run's conv dtype and pack on `platform`, 'auto' resolved (networks.conv_settings);
    None for state observations, which have no convs."""
    if cfg.env.obs != "pixels":
        return None
    return networks.conv_settings(cfg.agent, image_shape(cfg.env), platform)


def _first_lines(
    cfg: Config, runs: int, device: Any, sweep: dict[str, tuple] | None = None
) -> list[str]:
    """What a person should know before the first episode: where it runs, that it compiles
    first, and what a pixel run costs on a CPU. A swept field is named with its values, not the
    base config's one."""
    c = cfg.env
    swept = sweep or {}
    reward = "/".join(swept["env.reward"]) if "env.reward" in swept else c.reward
    algo = algo_name(cfg)
    if "agent.algo" in swept:
        algo = "/".join(swept["agent.algo"])
    elif "agent.actor" in swept or "cmc.enabled" in swept:
        algo = "sweep over " + ", ".join(f for f in ("agent.actor", "cmc.enabled") if f in swept)
    others = [f"{f}={','.join(map(str, v))}" for f, v in swept.items() if f not in train.CHOICES]
    convs = _convs(cfg, device.platform)
    conv_note = ""
    if convs:
        conv_note = f", {convs[0]} convs" + (f" packed by {convs[1]}" if convs[1] > 1 else "")
    lines = [
        f"{runs} run(s): {c.task} {reward}, {c.obs} observations, {algo}"
        + "".join(f", {o}" for o in others)
        + ", "
        f"{cfg.train.episodes} episodes, on {getattr(device, 'device_kind', device.platform)} "
        f"({device.platform}){conv_note}; the first episode compiles the program (~10-60 s)"
    ]
    big = sum(cfg.agent.conv_features) > 16
    if device.platform == "cpu" and c.obs == "pixels" and big:
        lines.append(
            "pixels on a CPU: every episode renders and trains conv nets, minutes per episode "
            "at this preset (README, 'Presets and what they cost'); for a quick run use "
            "--obs state, or --preset ci"
        )
    return lines


def restore_latest(cfg: Config, out: str, what: str) -> tuple[train.Program, Any, int]:
    """(program, state of every seed, its episode) from the latest checkpoint in out; `what`
    names the caller's purpose in the error when there is none."""
    program = train.make_program(cfg)
    ckpt = Checkpointer(os.path.join(out, "checkpoints"))
    latest = ckpt.latest()
    if latest is None:
        raise RunError(f"no checkpoint in {out!r} to {what}")
    state = ckpt.restore(latest, runs.init_seeds(program, cfg.train.seed, cfg.train.seeds))
    ckpt.close()
    return program, state, int(latest)


def rollout_video(cfg: Config, out: str, path: str, seed_index: int = 0, fps: int = 8) -> str:
    """Roll out one seed's trained actor (no exploration noise) and save the frames as a GIF."""
    import imageio.v2 as imageio

    program, state, _ = restore_latest(cfg, out, "make a video from")
    params = jax.tree.map(lambda x: x[seed_index], state.agent.params)
    view_env = train.make_env(cfg, pixels=True)

    @jax.jit
    def rollout(key):
        env_state = view_env.reset(key)

        def step(s, _):
            obs = s.obs[program.obs_key]
            phi = program.agent.encode_act(params, obs[None])
            a = program.agent.act(params, phi)[0]
            nxt = view_env.step(s, a)
            nxt = train._select(s.done < 0.5, nxt, s)
            return nxt, nxt.obs[train.PIXELS]

        _, frames = jax.lax.scan(step, env_state, None, length=cfg.env.episode_length)
        return jnp.concatenate([env_state.obs[train.PIXELS][None], frames])

    frames = np.asarray(rollout(jax.random.PRNGKey(10_000 + seed_index)))
    scale = max(1, math.ceil(256 / frames.shape[2]))
    frames = frames.repeat(scale, axis=1).repeat(scale, axis=2)
    imageio.mimsave(path, list(frames), duration=1.0 / fps, loop=0)
    return path
