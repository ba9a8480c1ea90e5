"""The runs axis: many runs of one Program (seeds x sweep variants) as one jitted function, on one
or several local devices.

`train.Program` says what one run does (`init`, `run_episode`); this module says how many runs
step together: their starting states on a leading axis (`init_seeds`), vmap, lax.map or both
over that axis (`over_seeds`, `resolve_seed_axis`), the jitted, state-donating episode
(`episode_fn`), and the axis split over devices (`place`, and shard_map inside `episode_fn`).
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence

import jax
import jax.numpy as jnp

from cmc_jax import networks
from cmc_jax.train import Program, RunParams, TrainState

EpisodeFn = Callable[[TrainState], tuple[TrainState, dict]]


def resolve_seed_axis(
    seed_axis: str, obs: str = "pixels", learn_every: str = "step", conv_form: str = "xla"
) -> str:
    """'auto' -> what measured fastest (BENCHMARKS.md). State observations have no convs, and
    vmap batches the runs' small dense layers into larger ones: 'vmap'. Pixels with updates every
    step: 'map', on a CPU and on an H100: vmap turns the per-seed convs into grouped convs, which
    neither backend runs well, and the updates are the cost. Pixels learning once per episode
    (the authors' schedule) on a GPU: 'split', whose 50 acting steps batch under vmap (one
    render callback for all worlds) and whose learning phases run one run at a time with plain
    convs: 20 `authors` reach runs (20K-frame replays) took 1.61 s an episode under split
    against 2.22 under vmap, on one H200 in one process (2026-12-22; 2.43 vmap against 5.58 map
    on 2026-12-21), and map's stacked outputs copy the replays (20 of 100K frames did not fit).
    Pixels learning every step whose convs are Pallas's (`conv_form`, the learning phase's
    resolved AgentConfig.conv_form): 'vmap', which batches the runs' convs without grouped
    ones (5 `fast` reach seeds: 1.46-1.50 s an episode against 2.27-2.80 under map with XLA's
    convs, on one H200, 2026-12-24). Others pass unchanged."""
    if seed_axis != "auto":
        return seed_axis
    if obs == "state":
        return "vmap"
    if learn_every == "episode" and jax.default_backend() == "gpu":
        return "split"
    return "vmap" if conv_form == "pallas" else "map"


def program_seed_axis(program: Program, seed_axis: str) -> str:
    """resolve_seed_axis for `program`'s config: its observations, schedule and conv form."""
    cfg = program.cfg  # (state runs resolve before the form is read: it is no matter there)
    form = networks.conv_form_setting(cfg.agent)
    return resolve_seed_axis(seed_axis, cfg.env.obs, cfg.agent.learn_every, form)


def seed_keys(seed: int, num_seeds: int) -> jax.Array:
    """The keys of seeds 0..num_seeds-1 of base seed `seed`: fold_in(PRNGKey(seed), i)."""
    return jax.vmap(lambda i: jax.random.fold_in(jax.random.PRNGKey(seed), i))(
        jnp.arange(num_seeds)
    )


def init_seeds(
    program: Program,
    seed: int,
    num_seeds: int,
    run_params: RunParams | None = None,
    variant_seeds: Sequence[int] | None = None,
) -> TrainState:
    """`num_seeds` runs on a leading axis; run i uses fold_in(PRNGKey(seed), i). With
    `run_params` (leaves [V]) there are V x num_seeds runs, variant-major: run v * num_seeds + i
    has variant v's values and seed i's key, so it starts exactly as seed i of variant v run
    alone. `variant_seeds` (V base seeds, a sweep over train.seed): variant v's keys are those
    of base seed variant_seeds[v] instead of `seed`."""
    if run_params is None:
        return _init_fn(program)(seed_keys(seed, num_seeds))
    variants = max(jnp.size(x) for x in jax.tree.leaves(run_params))
    hp = jax.tree.map(
        lambda x: jnp.repeat(jnp.broadcast_to(jnp.asarray(x), (variants,)), num_seeds),
        run_params,
    )
    bases = [seed] * variants if variant_seeds is None else list(variant_seeds)
    if len(bases) != variants:
        raise ValueError(f"{len(bases)} variant seeds for {variants} variants")
    keys = jnp.concatenate([seed_keys(int(s), num_seeds) for s in bases])
    return _init_fn(program)(keys, hp)


@functools.lru_cache(maxsize=8)
def _init_fn(program: Program) -> Callable:
    """program.init over the runs axis, jitted once per Program: a fresh jax.jit each call
    traced and compiled it again (~5 s for a pixel program on the 2-core CPU) for every run,
    resume and checkpoint restore of the same Program."""
    return jax.jit(jax.vmap(program.init))


def over_seeds(program: Program, seed_axis: str) -> EpisodeFn:
    """run_episode over a leading runs axis: vmap (all at once), lax.map (one after another) or
    split (acting under vmap, learning under lax.map); see TrainConfig.seed_axis. 'auto' is
    resolved by `resolve_seed_axis`."""
    seed_axis = program_seed_axis(program, seed_axis)
    if seed_axis == "map":
        return lambda state: jax.lax.map(program.run_episode, state)
    if seed_axis == "vmap":
        episode = jax.vmap(program.run_episode)
    else:
        episode = functools.partial(_split_episode, program)
    worlds = getattr(program.env, "worlds", None)
    if worlds is None:
        return episode

    def checked(state):  # at trace time: runs beyond the shared contact buffer's worlds
        runs = jax.tree.leaves(state)[0].shape[0]
        if runs > worlds:
            raise ValueError(
                f"{runs} runs under vmap, but the env's Warp contact buffer holds {worlds} "
                f"worlds: build the program with train.make_program(cfg, worlds={runs})"
            )
        return episode(state)

    return checked


def _split_episode(program: Program, state: TrainState) -> tuple[TrainState, dict]:
    """seed_axis='split': the runs' acting steps under vmap (their worlds step and render as one
    batch), then their learning phases one run after another (lax.map: each run's convs stay
    plain convs, not the grouped convs vmap makes of them, and a warm-up's cond still skips)."""
    state, steps, keys = jax.vmap(program.act_episode)(state)
    agent, mdl, losses = jax.lax.map(lambda sk: program.learn_phase(*sk), (state, keys))
    return jax.vmap(program.end_episode)(state.replace(agent=agent, model=mdl), steps, losses)


def _mesh(num_devices: int) -> jax.sharding.Mesh:
    return jax.make_mesh((num_devices,), ("seed",), devices=jax.local_devices()[:num_devices])


def episode_fn(program: Program, num_devices: int = 1, seed_axis: str = "vmap") -> EpisodeFn:
    """The episode over the runs axis, jitted and donating its state (no copy a call), with the
    axis split over `num_devices` local devices. Cached: a Program reused (train.make_program
    caches them) compiles its episode once, whether its axis is named or 'auto' resolves to it.

    `shard_map` gives each device its own slice of runs, so each device runs the unchanged episode
    over its runs and its own render callbacks (a jit over sharded inputs would gather every
    world's positions to one device for the host callback).
    """
    axis = program_seed_axis(program, seed_axis)
    return _episode_fn(program, num_devices, axis)


@functools.lru_cache(maxsize=8)  # Programs are few and live for the run
def _episode_fn(program: Program, num_devices: int, seed_axis: str) -> EpisodeFn:
    fn = over_seeds(program, seed_axis)
    if num_devices > 1:
        spec = jax.sharding.PartitionSpec("seed")
        fn = jax.shard_map(
            fn, mesh=_mesh(num_devices), in_specs=spec, out_specs=spec, check_vma=False
        )
    return jax.jit(fn, donate_argnums=0)


def place(state: TrainState, num_devices: int) -> TrainState:
    """Put a runs-leading state onto `num_devices` devices, split along the runs axis."""
    if num_devices == 1:
        return state
    sharding = jax.sharding.NamedSharding(_mesh(num_devices), jax.sharding.PartitionSpec("seed"))
    return jax.device_put(state, sharding)
