"""The training program and its host loop, on the `ci` preset (tiny nets, T = 10)."""

import csv
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cmc_jax import config as C
from cmc_jax import runner, train


@pytest.fixture
def fresh_programs():
    """Tests that patch the episode function need programs traced after the patch, and must not
    leave patched programs in the cache for the tests after them."""
    train.clear_program_cache()
    yield
    train.clear_program_cache()


def _cfg(algo="cacla+cmc", episodes=2, **env):
    return C.replace(C.ci(), agent={"algo": algo}, env=env, train={"episodes": episodes})


def _rows(out):
    with open(os.path.join(out, "metrics.csv"), newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.parametrize("algo", C.ALGOS)
def test_each_algo_runs_with_finite_metrics_and_distinct_seeds(algo, tmp_path):
    out = str(tmp_path / algo)
    runner.run(_cfg(algo), out, progress=False, plot=False)
    rows = _rows(out)
    assert len(rows) == 2 * 2  # episodes x seeds
    for r in rows:
        for k in train.METRIC_NAMES:
            assert np.isfinite(float(r[k])), (k, r)
        assert 1 <= float(r["env_steps"]) <= 10
    # The two seeds start from different parameters, targets and noise, so they learn differently.
    s0 = [r for r in rows if r["seed"] == "0"]
    s1 = [r for r in rows if r["seed"] == "1"]
    for k in ("critic_loss", "rec_loss"):
        assert all(a[k] != b[k] for a, b in zip(s0, s1, strict=True)), k
    # Learning started inside the first episode (warm-up is 8 transitions) and produced losses.
    assert float(rows[-1]["critic_loss"]) > 0.0
    cmc = algo.endswith("+cmc")
    assert (float(rows[-1]["model_loss"]) > 0.0) == cmc
    if not cmc:
        assert all(float(r["planner_fraction"]) == 0.0 for r in rows)
    assert os.path.exists(os.path.join(out, "config.json"))


def test_resume_reproduces_the_uninterrupted_rows(tmp_path):
    cfg4 = _cfg(episodes=4)
    straight = str(tmp_path / "straight")
    runner.run(cfg4, straight, progress=False, plot=False)
    split = str(tmp_path / "split")
    runner.run(_cfg(episodes=2), split, progress=False, plot=False)
    runner.run(cfg4, split, resume=True, progress=False, plot=False)
    a, b = _rows(straight), _rows(split)
    assert len(a) == len(b) == 8
    for ra, rb in zip(a, b, strict=True):
        ra.pop("wall_s"), rb.pop("wall_s")
        assert ra == rb


def test_time_limit_stops_at_a_chunk_boundary_with_a_checkpoint_and_resumes(tmp_path):
    from cmc_jax.checkpoint import Checkpointer

    out = str(tmp_path / "limited")
    cfg = C.replace(_cfg(episodes=6), train={"episodes_per_chunk": 2, "checkpoint_every": 100})
    # Any limit shorter than one chunk: the first chunk runs, then the prediction stops the run.
    summary = runner.run(cfg, out, progress=False, plot=False, time_limit_s=1e-6)
    assert summary["episodes"] == 2
    assert Checkpointer(os.path.join(out, "checkpoints")).latest() == 2
    assert runner.run(cfg, out, resume=True, progress=False, plot=False)["episodes"] == 6
    assert [int(r["episode"]) for r in _rows(out)][::2] == [1, 2, 3, 4, 5, 6]


def test_resume_drops_rows_after_the_last_checkpoint(tmp_path):
    out = str(tmp_path / "run")
    cfg = C.replace(_cfg(episodes=3), train={"checkpoint_every": 2})
    runner.run(cfg, out, progress=False, plot=False)
    # Simulate a crash after episode 3 was logged but before its checkpoint: drop checkpoint 3.
    ckpt_dir = os.path.join(out, "checkpoints")
    import shutil

    shutil.rmtree(os.path.join(ckpt_dir, "3"))
    # An incomplete save (what SIGKILL during a save leaves) must be ignored.
    os.makedirs(os.path.join(ckpt_dir, "4.orbax-checkpoint-tmp-1234"))
    reference = _rows(out)
    runner.run(cfg, out, resume=True, progress=False, plot=False)
    again = _rows(out)
    assert [r["episode"] for r in again] == [r["episode"] for r in reference]
    for ra, rb in zip(reference, again, strict=True):
        ra.pop("wall_s"), rb.pop("wall_s")
        assert ra == rb


def test_refuses_non_empty_out_dir_without_resume(tmp_path):
    out = tmp_path / "busy"
    out.mkdir()
    (out / "something.txt").write_text("keep me")
    with pytest.raises(runner.RunError, match="not empty.*--resume"):
        runner.run(_cfg(), str(out), progress=False, plot=False)
    assert (out / "something.txt").read_text() == "keep me"


def test_nan_guard_names_loss_episode_seed_and_keeps_last_good_checkpoint(
    tmp_path, monkeypatch, fresh_programs
):
    original = train.Program.run_episode

    def poisoned(self, state):
        state, m = original(self, state)
        # Every seed goes bad in episode 2; the guard must report the first (seed 0).
        m = {**m, "critic_loss": jnp.where(state.episode == 2, jnp.nan, m["critic_loss"])}
        return state, m

    monkeypatch.setattr(train.Program, "run_episode", poisoned)
    out = str(tmp_path / "nan")
    with pytest.raises(runner.RunError, match=r"critic_loss .* episode 2, seed 0"):
        runner.run(_cfg(episodes=3), out, progress=False, plot=False)
    from cmc_jax.checkpoint import Checkpointer

    assert Checkpointer(os.path.join(out, "checkpoints")).latest() == 1


def test_nan_guard_without_checkpoints_does_not_promise_one():
    metrics = {k: np.zeros((2, 3)) for k in runner.LOSSES}
    metrics[runner.LOSSES[0]][1, 2] = np.inf
    with pytest.raises(runner.RunError, match=r"episode 7, seed 2; this run writes no checkpoints"):
        runner._check_finite(metrics, 5, checkpoint=False)
    runner._check_finite({k: np.zeros((2, 3)) for k in runner.LOSSES}, 5, checkpoint=False)


def test_episode_program_is_traced_once(monkeypatch, fresh_programs):
    traces = []
    original = train.Program.run_episode

    def counted(self, state):
        traces.append(1)
        return original(self, state)

    monkeypatch.setattr(train.Program, "run_episode", counted)
    program = train.make_program(_cfg())
    fn = program.compiled
    state = program.init_seeds(0, 2)
    for _ in range(4):
        state, m = fn(state)
    jax.block_until_ready(m)
    # A second run of the same settings (other episodes / seeds) reuses the compiled program.
    again = train.make_program(C.replace(_cfg(), train={"episodes": 7, "seeds": 3}))
    assert again is program
    state, m = again.compiled(state)
    assert len(traces) == 1
    assert int(state.episode[0]) == 5


def test_plot_command_writes_a_png(tmp_path):
    out = str(tmp_path / "p")
    runner.run(_cfg(episodes=2), out, progress=False, plot=True)
    png = os.path.join(out, "plots", "learning_curve.png")
    assert os.path.getsize(png) > 10_000
    from experiments import plot

    target = str(tmp_path / "fig.png")
    plot.main([out, "--out", target])
    with open(target, "rb") as f:
        assert f.read(8) == b"\x89PNG\r\n\x1a\n"
    # Own labels and extra panels; mismatched labels and unknown columns are refused.
    wide = str(tmp_path / "wide.png")
    plot.main([out, "--out", wide, "--labels", "mine", "--extra", "plan_shift,r_int"])
    assert os.path.getsize(wide) > os.path.getsize(target)
    with pytest.raises(ValueError, match="2 labels for 1 runs"):
        plot.main([out, "--out", wide, "--labels", "a,b"])
    with pytest.raises(ValueError, match="no column 'nope'"):
        plot.main([out, "--out", wide, "--extra", "nope"])


def test_planner_diagnostics_measure_the_plans_change(tmp_path):
    """K = 0 gradient steps return the actor's proposal: no shift, no gain. K > 0 moves it.
    Model-free algos log zeros. (State observations: the diagnostics do not depend on pixels, and
    three pixel programs cost the suite ~100 s of compiling.)"""
    rows = {}
    for name, algo, iters in (("k0", "cacla+cmc", 0), ("k5", "cacla+cmc", 5), ("mf", "cacla", 5)):
        cfg = C.replace(
            C.ci(),
            env={"obs": "state"},
            agent={"algo": algo},
            cmc={"plan_iters": iters},
            train={"episodes": 2},
        )
        runner.run(cfg, str(tmp_path / name), progress=False, plot=False)
        rows[name] = _rows(str(tmp_path / name))
    for r in rows["k0"] + rows["mf"]:
        assert float(r["plan_shift"]) == 0.0 and float(r["plan_gain"]) == 0.0
    assert all(float(r["plan_shift"]) > 0.0 for r in rows["k5"])
    assert all(float(r["plan_gain"]) <= 1.0 for r in rows["k5"])


def test_seed_axis_map_gives_the_rows_of_vmap(tmp_path):
    """lax.map over seeds (the CPU default) and vmap compute the same per-seed episodes; only the
    convolution kernels differ (grouped under vmap), so losses agree to float rounding."""
    rows = {}
    for axis in ("vmap", "map"):
        cfg = C.replace(_cfg(episodes=2), train={"seed_axis": axis})
        runner.run(cfg, str(tmp_path / axis), progress=False, plot=False)
        rows[axis] = _rows(str(tmp_path / axis))
    assert len(rows["vmap"]) == len(rows["map"]) == 4
    for a, b in zip(rows["vmap"], rows["map"], strict=True):
        for k in ("episode", "seed", "env_steps", "success", "planner_fraction", "return_ext"):
            assert a[k] == b[k], (k, a, b)
        for k in ("critic_loss", "actor_loss", "rec_loss", "model_loss", "model_error"):
            x, y = float(a[k]), float(b[k])
            assert abs(x - y) <= 1e-4 * max(1.0, abs(x)), (k, x, y)
    assert train.resolve_seed_axis("auto") == "map"  # pixels, on a CPU backend
    assert train.resolve_seed_axis("auto", "state") == "vmap"


def test_warm_up_steps_leave_agent_and_model_untouched_then_learning_starts():
    """Under lax.map the warm-up skips the updates with a cond: no parameter, optimiser state or
    target moves and the losses read 0 until the replay holds warmup_steps transitions, and the
    first episode after it does update. (Under vmap the cond is a select of both branches; the
    map-vs-vmap test above checks that the two give the same rows through a warm-up.)"""
    cfg = C.replace(_cfg(episodes=2), agent={"warmup_steps": 11}, train={"seed_axis": "map"})
    prog = train.make_program(cfg)
    run = jax.jit(prog.over_seeds("map"))
    start = prog.init_seeds(0, 2)
    after1, m1 = run(start)  # T = 10 steps: 10 transitions stored, one short of the warm-up
    for name, a, b in (("agent", start.agent, after1.agent), ("model", start.model, after1.model)):
        for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y), err_msg=name)
    for k in ("critic_loss", "actor_loss", "rec_loss", "model_loss"):
        assert np.all(np.asarray(m1[k]) == 0.0), k
    after2, m2 = run(after1)
    before, now = jax.tree.leaves(after1.agent.params), jax.tree.leaves(after2.agent.params)
    assert all(not np.array_equal(x, y) for x, y in zip(before, now, strict=True))
    for k in ("critic_loss", "model_loss"):
        assert np.all(np.asarray(m2[k]) > 0.0), k
