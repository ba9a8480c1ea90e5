"""runs.py, the runs axis: vmap and lax.map over runs give the same rows, runs of a sweep equal
the same runs alone, and a Program's episode compiles once however often it is reused. Runs split
over devices: test_sharding.py."""

import csv
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cmc_jax import config as C
from cmc_jax import runner, runs, train


def _cfg(algo="cacla+cmc", episodes=2, **env):
    return C.with_algo(C.replace(C.ci(), env=env, train={"episodes": episodes}), algo)


def _rows(out):
    with open(os.path.join(out, "metrics.csv"), newline="") as f:
        return list(csv.DictReader(f))


def _leaves_close(a, b, rtol=1e-6, atol=1e-7):
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=rtol, atol=atol)


def test_episode_program_is_traced_once(monkeypatch, fresh_programs):
    traces = []
    original = train.Program.run_episode

    def counted(self, state):
        traces.append(1)
        return original(self, state)

    monkeypatch.setattr(train.Program, "run_episode", counted)
    program = train.make_program(_cfg(obs="state"))  # tracing does not depend on the obs
    fn = runs.episode_fn(program)
    state = runs.init_seeds(program, 0, 2)
    for _ in range(4):
        state, m = fn(state)
    jax.block_until_ready(m)
    # A second run of the same settings (other episodes / seeds) reuses the compiled program.
    again = train.make_program(C.replace(_cfg(obs="state"), train={"episodes": 7, "seeds": 3}))
    assert again is program
    state, m = runs.episode_fn(again)(state)
    assert len(traces) == 1
    assert int(state.episode[0]) == 5


@pytest.mark.xdist_group("warp")  # one worker compiles Warp's kernels (~40 s cold)
def test_warp_grasp_runs_under_vmap_give_the_rows_of_lax_map(tmp_path):
    """impl='warp': the runs of one vmap share MuJoCo Warp's contact buffer (sized by the runner
    for all of them); had it been too small or mixed up between worlds, the runs would not
    match the same runs one by one under lax.map, where each run has a buffer of its own."""
    pytest.importorskip("warp", reason="impl='warp' needs warp-lang (the ecosystem extra)")
    rows = {}
    for axis in ("vmap", "map"):
        # 6 steps, learning from the 4th: Warp's CPU kernels take ~0.4 s a step
        cfg = C.replace(
            _cfg(episodes=1, task="grasp", obs="state", impl="warp", episode_length=6),
            agent={"warmup_steps": 4},
            train={"seed_axis": axis},
        )
        runner.run(cfg, str(tmp_path / axis), progress=False, plot=False, checkpoint=False)
        rows[axis] = _rows(str(tmp_path / axis))
    assert len(rows["vmap"]) == 2 and float(rows["map"][-1]["critic_loss"]) > 0
    for a, b in zip(rows["vmap"], rows["map"], strict=True):
        for k in ("episode", "seed", "env_steps", "success", "return_ext", "planner_fraction"):
            assert a[k] == b[k], (k, a, b)
        for k in ("critic_loss", "actor_loss", "model_loss", "model_error"):
            x, y = float(a[k]), float(b[k])
            assert abs(x - y) <= 1e-4 * max(1.0, abs(x)), (k, x, y)
    # More runs under one vmap than the buffer's worlds: refused at trace time, with the fix.
    program = train.make_program(cfg, worlds=2)
    with pytest.raises(ValueError, match="3 runs under vmap.*worlds=3"):
        runs.episode_fn(program, 1, "vmap")(runs.init_seeds(program, 0, 3))


@pytest.mark.xdist_group("ci_pixels")  # its map run is test_train's CACLA+CMC pixel program
def test_seed_axis_map_gives_the_rows_of_vmap(tmp_path):
    """lax.map over seeds (the CPU default) and vmap compute the same per-seed episodes; only the
    convolution kernels differ (grouped under vmap), so losses agree to float rounding."""
    rows = {}
    # One episode: it already learns (ci warms up on 8 of its 10 steps), and a pixel episode
    # under vmap costs ~10 s of the 2-core CPU (grouped convolutions).
    for axis in ("vmap", "map"):
        cfg = C.replace(_cfg(episodes=1), train={"seed_axis": axis})
        runner.run(cfg, str(tmp_path / axis), progress=False, plot=False)
        rows[axis] = _rows(str(tmp_path / axis))
    assert len(rows["vmap"]) == len(rows["map"]) == 2
    assert float(rows["map"][0]["critic_loss"]) > 0  # the episode made updates
    for a, b in zip(rows["vmap"], rows["map"], strict=True):
        for k in ("episode", "seed", "env_steps", "success", "planner_fraction", "return_ext"):
            assert a[k] == b[k], (k, a, b)
        for k in ("critic_loss", "actor_loss", "rec_loss", "model_loss", "model_error"):
            x, y = float(a[k]), float(b[k])
            assert abs(x - y) <= 1e-4 * max(1.0, abs(x)), (k, x, y)
    assert runs.resolve_seed_axis("auto") == "map"  # pixels, on a CPU backend
    # ... and 'auto' is the same compiled episode as the axis it resolves to.
    program = train.make_program(_cfg())
    assert runs.episode_fn(program, 1, "auto") is runs.episode_fn(program, 1, "map")
    assert runs.resolve_seed_axis("auto", "state") == "vmap"
    assert runs.resolve_seed_axis("auto", "pixels", "episode") == "map"  # still the CPU


def _stacked_bytes(fn, state) -> list[int]:
    """Bytes of the stacked outputs (ys) of each top-level scan in fn's program: lax.map's
    outputs, and the episode scan's per-step rows."""
    eqns = jax.make_jaxpr(fn)(state).eqns
    return [
        sum(v.aval.size * v.aval.dtype.itemsize for v in e.outvars[e.params["num_carry"] :])
        for e in eqns
        if e.primitive.name == "scan"
    ]


@pytest.mark.xdist_group("ci_pixels")  # its map program is the test above's, learning per episode
def test_seed_axis_split_gives_the_rows_of_map_and_stacks_no_replay():
    """'split' (acting under vmap, the learning phase under lax.map) computes the runs' episodes
    that lax.map does: counts and returns exactly, losses and parameters to float rounding (the
    acting encoder's convs are grouped under vmap). Its lax.map returns agent and model states
    only; a lax.map of whole episodes stacks a second copy of every replay."""
    cfg = C.replace(_cfg(episodes=2), agent={"learn_every": "episode"})
    program = train.make_program(cfg)
    out = {}
    for axis in ("split", "map"):
        state = runs.init_seeds(program, 0, 2)
        fn = runs.episode_fn(program, 1, axis)
        rows = []
        for _ in range(2):
            state, m = fn(state)
            rows.append(jax.device_get(m))
        out[axis] = state, rows
    (s_split, r_split), (s_map, r_map) = out["split"], out["map"]
    assert float(r_map[0]["critic_loss"][1]) > 0 and float(r_map[1]["rec_loss"][0]) > 0
    for a, b in zip(r_split, r_map, strict=True):
        assert a.keys() == b.keys()
        for k in ("success", "return_ext", "planner_fraction", "env_steps"):
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)
        for k in ("critic_loss", "actor_loss", "rec_loss", "model_loss", "model_error"):
            np.testing.assert_allclose(a[k], b[k], rtol=1e-4, atol=1e-6, err_msg=k)
    _leaves_close(s_split.agent.params, s_map.agent.params, rtol=1e-4, atol=1e-6)
    _leaves_close(s_split.model, s_map.model, rtol=1e-4, atol=1e-6)
    np.testing.assert_array_equal(s_split.replay.frames, s_map.replay.frames)
    np.testing.assert_array_equal(s_split.episode, [2, 2])

    def nbytes(tree):
        return sum(x.size * x.dtype.itemsize for x in jax.tree.leaves(tree))

    rest = nbytes(s_map) - nbytes(s_map.replay)  # the states but their replays
    assert nbytes(s_map.replay) > 4 * rest
    assert max(_stacked_bytes(runs.over_seeds(program, "split"), s_map)) < rest
    assert max(_stacked_bytes(runs.over_seeds(program, "map"), s_map)) > nbytes(s_map.replay)


def test_auto_seed_axis_splits_pixel_runs_that_learn_once_per_episode_on_a_gpu(monkeypatch):
    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
    assert runs.resolve_seed_axis("auto", "pixels", "episode") == "split"
    assert runs.resolve_seed_axis("auto", "pixels", "step") == "map"
    assert runs.resolve_seed_axis("auto", "state", "step") == "vmap"
    assert runs.resolve_seed_axis("map", "pixels", "episode") == "map"
    # Pixel runs learning every step in Pallas's form share one vmap (no grouped convs) ...
    assert runs.resolve_seed_axis("auto", "pixels", "step", "pallas") == "vmap"
    assert runs.resolve_seed_axis("auto", "pixels", "episode", "pallas") == "split"
    assert runs.resolve_seed_axis("map", "pixels", "step", "pallas") == "map"
    # ... which is what a `fast` program resolves to on a GPU ('auto' conv_form: Pallas's),
    # and, with XLA's convs, map as before. Building a Program compiles nothing.
    fast = C.replace(C.fast(), env={"obs": "pixels"})
    assert runs.program_seed_axis(train.make_program(fast), "auto") == "vmap"
    xla = C.replace(fast, agent={"conv_form": "xla"})
    assert runs.program_seed_axis(train.make_program(xla), "auto") == "map"
    state = C.replace(C.fast(), env={"obs": "state"})  # no convs: its conv_form is no matter
    assert runs.program_seed_axis(train.make_program(state), "auto") == "vmap"


def test_a_program_in_pallass_form_runs_its_seeds_under_vmap_where_auto_is_asked():
    """On any backend, a pixel program whose learning convs are Pallas's (conv_form) gets vmap
    from 'auto': the same cached episode function as 'vmap' named (nothing compiled here)."""
    cfg = C.replace(_cfg(obs="pixels"), agent={"conv_form": "pallas"})
    program = train.make_program(cfg)
    assert runs.program_seed_axis(program, "auto") == "vmap"
    assert runs.episode_fn(program, 1, "auto") is runs.episode_fn(program, 1, "vmap")


def test_runs_inside_a_sweep_equal_the_same_runs_alone():
    """Two points (alpha_plan, tau, the critic's and the model's learning rates) x 2 seeds as one
    program: each run's metrics are those of the same config run alone (exact under lax.map for
    counts and returns, 1e-5 for losses)."""
    cfg = C.replace(C.ci(), env={"obs": "state"}, train={"seed_axis": "map"})
    points = [
        {"cmc": {"plan_lr": 0.01, "lr_model": 1e-3}, "agent": {"tau": 1e-3, "lr_critic": 1e-3}},
        {"cmc": {"plan_lr": 3.0, "lr_model": 1e-2}, "agent": {"tau": 0.5, "lr_critic": 1e-2}},
    ]
    configs = [C.replace(cfg, **p) for p in points]
    prog = train.make_program(cfg)
    hp = jax.tree.map(lambda *xs: jnp.stack(xs), *[train.run_params(c) for c in configs])
    swept = runs.init_seeds(prog, 0, 2, run_params=hp)
    run = jax.jit(runs.over_seeds(prog, "map"))
    for _ in range(2):
        swept, m_swept = run(swept)
    for v, alone_cfg in enumerate(configs):
        alone_prog = train.make_program(alone_cfg)
        alone = runs.init_seeds(alone_prog, 0, 2)
        alone_run = jax.jit(runs.over_seeds(alone_prog, "map"))
        for _ in range(2):
            alone, m_alone = alone_run(alone)
        for k, x in m_alone.items():
            got = np.asarray(m_swept[k])[2 * v : 2 * v + 2]
            if k in ("env_steps", "success", "return_ext", "planner_fraction"):
                np.testing.assert_array_equal(got, np.asarray(x), err_msg=k)
            else:
                np.testing.assert_allclose(got, np.asarray(x), rtol=1e-5, atol=1e-7, err_msg=k)
        _leaves_close(jax.tree.map(lambda x, v=v: x[2 * v : 2 * v + 2], swept.agent), alone.agent)
    # The points really differ in what the planner did and how far the targets moved.
    shift = np.asarray(m_swept["plan_shift"])
    assert not np.allclose(shift[:2], shift[2:])
    np.testing.assert_allclose(swept.agent.tau, [1e-3, 1e-3, 0.5, 0.5], rtol=1e-7)
