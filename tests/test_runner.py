"""runner.py, the host loop: chunks and the time limit, the NaN guard, loggers and plots,
config.json old and new, sweeps (one program, one directory per point) and what the first lines
say. Its resume contract is test_resume.py.

Runs are the ci preset (2 seeds, T = 10), mostly reach CACLA+CMC, so that tests share compiled
episodes.
"""

import csv
import glob
import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cmc_jax import agents, networks, runner, runs, train
from cmc_jax import config as C

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# A committed run from before agent.actor and cmc.enabled: its config.json says agent.algo.
LEGACY_RUN = os.path.join(REPO, "results", "runs_short", "short", "reach_dense", "ddpg+cmc")


def _cfg(algo="cacla+cmc", episodes=2, **env):
    return C.with_algo(C.replace(C.ci(), env=env, train={"episodes": episodes}), algo)


def _rows(out):
    with open(os.path.join(out, "metrics.csv"), newline="") as f:
        return list(csv.DictReader(f))


def test_time_limit_stops_at_a_chunk_boundary_with_a_checkpoint_and_resumes(tmp_path):
    from cmc_jax.checkpoint import Checkpointer

    out = str(tmp_path / "limited")
    # State observations: pixel runs' checkpoints resume in test_resume.
    cfg = C.replace(
        _cfg(episodes=6, obs="state"), train={"episodes_per_chunk": 2, "checkpoint_every": 100}
    )
    # Any limit shorter than one chunk: the first chunk runs, then the prediction stops the run.
    summary = runner.run(cfg, out, progress=False, plot=False, time_limit_s=1e-6)
    assert summary["episodes"] == 2
    assert Checkpointer(os.path.join(out, "checkpoints")).latest() == 2
    assert runner.run(cfg, out, resume=True, progress=False, plot=False)["episodes"] == 6
    assert [int(r["episode"]) for r in _rows(out)][::2] == [1, 2, 3, 4, 5, 6]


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
        runner.run(_cfg(episodes=3, obs="state"), out, progress=False, plot=False)
    from cmc_jax.checkpoint import Checkpointer

    assert Checkpointer(os.path.join(out, "checkpoints")).latest() == 1


def test_a_run_whose_directory_is_moved_away_stops_naming_what_is_gone(tmp_path, monkeypatch):
    from cmc_jax.checkpoint import Checkpointer

    out, moved = str(tmp_path / "run"), str(tmp_path / "elsewhere")
    original, writes = runner._Loggers.write, []

    def write_then_move(self, rows):
        original(self, rows)
        writes.append(1)
        if len(writes) == 2:  # after the second chunk's rows, as `mv results aside` did
            os.rename(out, moved)

    monkeypatch.setattr(runner._Loggers, "write", write_then_move)
    cfg = C.replace(
        _cfg(episodes=3, obs="state"), train={"episodes_per_chunk": 1, "checkpoint_every": 1}
    )
    with pytest.raises(
        runner.RunError, match=r"at episode 2: .*run/metrics.csv, .*run/checkpoints are gone"
    ):
        runner.run(cfg, out, progress=False, plot=False)
    assert not os.path.exists(out)  # nothing half-recreated where the run was
    assert [int(r["episode"]) for r in _rows(moved)] == [1, 1, 2, 2]
    assert Checkpointer(os.path.join(moved, "checkpoints")).latest() == 1


def test_nan_guard_without_checkpoints_does_not_promise_one():
    losses = ("critic_loss", "model_loss")
    metrics = {k: np.zeros((2, 3)) for k in losses}
    metrics["critic_loss"][1, 2] = np.inf
    with pytest.raises(runner.RunError, match=r"episode 7, seed 2; this run writes no checkpoints"):
        runner._check_finite(metrics, losses, 5, checkpoint=False)
    runner._check_finite({k: np.zeros((2, 3)) for k in losses}, losses, 5, checkpoint=False)


def test_plot_command_writes_a_png(tmp_path):
    out = str(tmp_path / "p")
    runner.run(_cfg(episodes=2, obs="state"), out, progress=False, plot=True)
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


def test_config_json_from_before_the_new_fields_reads_as_what_it_ran():
    d = runner.config_to_dict(C.fast())
    for section, fields in runner.LEGACY_DEFAULTS.items():
        for name in fields:
            del d[section][name]
    old = runner.config_from_dict(d)
    assert old.cmc.plan_units == "normalised" and old.cmc.r_int_forget == 1.0
    assert old.agent.target_update == "per_gradient_step"
    assert old.agent.conv_pack == 1  # the plain convs it ran with, not today's 'auto'
    assert runner.config_from_dict(runner.config_to_dict(C.fast())) == C.fast()
    # 'auto' round-trips as 'auto', and an explicit pack as its int
    packed = C.replace(C.authors(), agent={"conv_pack": 2})
    assert runner.config_from_dict(runner.config_to_dict(packed)).agent.conv_pack == 2
    assert runner.config_from_dict(runner.config_to_dict(C.authors())).agent.conv_pack == "auto"


def test_the_program_of_one_fast_pixel_run_on_a_gpu_learns_in_xlas_form():
    """program_config: conv_form 'auto' is Pallas's on a GPU for `fast`, whose runs then share a
    vmap; one run alone has nothing to batch and gets XLA's form, named in the program's config
    (and so run_info.json's conv_form); several runs, a CPU, or a named form keep cfg as given,
    the same object, so that make_program's cache and the compiled episode are shared."""
    fast = C.replace(C.fast(), env={"obs": "pixels"})
    one = runner.program_config(fast, 1, "gpu")
    assert one.agent.conv_form == "xla"
    assert C.replace(one, agent={"conv_form": "auto"}) == fast  # nothing else changes
    axis = {  # what seed_axis 'auto' makes of each program's form on a GPU
        n: runs.resolve_seed_axis(
            "auto", "pixels", "step", networks.conv_form_setting(c.agent, "gpu")
        )
        for n, c in ((1, one), (5, fast))
    }
    assert axis == {1: "map", 5: "vmap"}
    assert runner.program_config(fast, 5, "gpu") is fast
    assert runner.program_config(fast, 1, "cpu") is fast
    named = C.replace(fast, agent={"conv_form": "pallas"})
    assert runner.program_config(named, 1, "gpu") is named


def test_a_resume_refuses_convs_that_auto_resolves_otherwise_here(tmp_path):
    # A pixel run begun on a GPU (bf16, packed by 2) and resumed on this CPU, where 'auto' is
    # fp32 unpacked, would not write the rows of an uninterrupted run.
    cfg = C.replace(C.authors(), env={"obs": "pixels"})
    point = tmp_path / "enabled=true"  # a sweep's point: run_info.json one level down
    point.mkdir()
    (point / "run_info.json").write_text(
        json.dumps({"device": "H100", "convs": {"compute_dtype": "bfloat16", "conv_pack": 2}})
    )
    with pytest.raises(runner.RunError, match="bfloat16 convs, conv_pack 2 .* float32, 1"):
        runner._check_resume_convs(str(tmp_path), cfg)
    (point / "run_info.json").write_text(
        json.dumps({"device": "cpu", "convs": {"compute_dtype": "float32", "conv_pack": 1}})
    )
    runner._check_resume_convs(str(tmp_path), cfg)  # the same convs: resumes
    state = C.replace(cfg, env={"obs": "state"})
    runner._check_resume_convs(str(tmp_path), state)  # no convs to differ


def test_a_committed_config_json_with_agent_algo_loads_as_its_actor_and_cmc_switch():
    with open(os.path.join(LEGACY_RUN, "config.json")) as f:
        d = json.load(f)
    assert d["agent"]["algo"] == "ddpg+cmc" and "actor" not in d["agent"]
    cfg = runner.load_config(os.path.join(LEGACY_RUN, "config.json"))
    assert (cfg.agent.actor, cfg.cmc.enabled, C.algo_name(cfg)) == ("ddpg", True, "ddpg+cmc")
    # The other fields are the file's, not the defaults'.
    assert cfg.env.reward == d["env"]["reward"] == "dense"
    assert cfg.agent.batch_size == d["agent"]["batch_size"]
    # Read again as written today, the run is the same config.
    assert runner.config_from_dict(runner.config_to_dict(cfg)) == cfg


def test_a_plot_labels_runs_of_either_config_form(tmp_path):
    from cmc_jax import plotting

    old = plotting.load_run(LEGACY_RUN)
    assert (old["label"], old["cmc"]) == ("DDPG+CMC", True)
    new = str(tmp_path / "run")
    os.makedirs(new)
    with open(os.path.join(new, "config.json"), "w") as f:
        json.dump(runner.config_to_dict(C.with_algo(C.ci(), "cacla")), f)
    with open(os.path.join(new, "metrics.csv"), "w") as f:
        f.write("episode,seed,success\n1,0,0.0\n")
    assert (plotting.load_run(new)["label"], plotting.load_run(new)["cmc"]) == ("CACLA", False)


def test_a_sweep_over_the_actor_rule_and_the_cmc_switch_gives_each_run_its_pair():
    cfg = C.with_algo(C.ci(), "cacla+cmc")
    sweep = runner.parse_sweep(["agent.actor=ddpg,cacla", "cmc.enabled=false,true"])
    assert sweep == {"agent.actor": ("ddpg", "cacla"), "cmc.enabled": (False, True)}
    # sweep.json keeps the values as json reads them back on a resume.
    assert {k: tuple(v) for k, v in json.loads(json.dumps(sweep)).items()} == sweep
    assert runner.is_mixed(sweep)
    variants = runner.sweep_variants(cfg, sweep)
    expected = [
        (os.path.join("ddpg", "enabled=false"), "ddpg"),
        (os.path.join("ddpg", "enabled=true"), "ddpg+cmc"),
        (os.path.join("cacla", "enabled=false"), "cacla"),
        (os.path.join("cacla", "enabled=true"), "cacla+cmc"),
    ]
    assert [(n, C.algo_name(v)) for n, v in variants] == expected
    for _, v in variants:
        hp = train.run_params(v)
        assert int(hp.actor_rule) == agents.RULE_INDEX[v.agent.actor]
        assert bool(hp.cmc) == v.cmc.enabled
        assert C.replace(v, agent={"actor": "cacla"}, cmc={"enabled": True}) == cfg


def test_the_algo_shortcut_sweeps_both_fields_under_the_shortcut_names():
    cfg = C.ci()
    sweep = runner.parse_sweep(["agent.algo=" + ",".join(C.ALGOS), "env.reward=dense"])
    variants = runner.sweep_variants(cfg, sweep)
    assert [n for n, _ in variants] == [os.path.join(a, "dense") for a in C.ALGOS]
    for (name, v), algo in zip(variants, C.ALGOS, strict=True):
        assert v == C.replace(C.with_algo(cfg, algo), env={"reward": "dense"}), name
        assert bool(train.run_params(v).cmc) == algo.endswith("+cmc")
    with pytest.raises(runner.RunError, match="either the shortcut or the fields"):
        runner.parse_sweep(["agent.algo=ddpg,cacla", "cmc.enabled=true,false"])
    with pytest.raises(runner.RunError, match=r"\['on'\] not among \('true', 'false'\)"):
        runner.parse_sweep(["cmc.enabled=on"])
    with pytest.raises(runner.RunError, match=r"\['td3'\] not among \('ddpg', 'cacla'\)"):
        runner.parse_sweep(["agent.actor=ddpg,td3"])


def _metrics(out):
    with open(os.path.join(out, "metrics.csv"), newline="") as f:
        return list(csv.DictReader(f))


def test_a_mixed_sweep_gives_each_run_the_rows_it_has_alone(tmp_path):
    """Actor rule, CMC on/off, reward and alpha as per-run data in ONE program: each point's rows
    are those of the same config run alone (counts and returns exactly, losses to 1e-5)."""
    cfg = C.replace(
        C.ci(), env={"obs": "state"}, train={"seeds": 1, "episodes": 2, "seed_axis": "map"}
    )
    sweep = {
        "agent.algo": ("ddpg", "cacla+cmc"),
        "env.reward": ("dense", "sparse"),
        "cmc.plan_lr": (0.01, 3.0),
    }
    root = str(tmp_path / "sweep")
    runner.run(cfg, root, progress=False, plot=False, sweep=sweep)
    names = [n for n, _ in runner.sweep_variants(cfg, sweep)]
    assert names[0] == os.path.join("ddpg", "dense", "plan_lr=0.01") and len(names) == 8
    # Both actor rules, CMC off and on, both rewards and an alpha other than the base's, alone
    # (alphas alone: test_runs' test_runs_inside_a_sweep_equal_the_same_runs_alone).
    for algo, reward, alpha in (("ddpg", "dense", 0.01), ("cacla+cmc", "sparse", 3.0)):
        alone = str(tmp_path / f"{algo}_{reward}_{alpha}")
        one = C.replace(C.with_algo(cfg, algo), env={"reward": reward}, cmc={"plan_lr": alpha})
        runner.run(one, alone, progress=False, plot=False)
        point = os.path.join(root, algo, reward, f"plan_lr={alpha:g}")
        with open(os.path.join(point, "config.json")) as f:
            assert runner.config_from_dict(json.load(f)) == one
        for a, b in zip(_metrics(alone), _metrics(point), strict=True):
            for k in ("episode", "seed", "env_steps", "success", "return_ext", "planner_fraction"):
                assert a[k] == b[k], (algo, reward, alpha, k, a[k], b[k])
            for k in train.make_program(one).metric_names:
                x, y = float(a[k]), float(b[k])
                assert abs(x - y) <= 1e-5 * max(1.0, abs(x)), (algo, reward, alpha, k, x, y)


def test_a_sweep_over_the_base_seed_gives_each_point_the_rows_of_that_seed_alone(tmp_path):
    """train.seed as a sweep field: tuning and fresh seeds as points of one program. The point
    seed=7 has the rows of the run alone with train.seed 7 (its keys, not the base's), and
    differs from the point seed=0 (the base's keys; sweeps of other fields test those rows)."""
    assert runner.parse_sweep(["train.seed=0,100"]) == {"train.seed": (0, 100)}
    with pytest.raises(runner.RunError, match="integers"):
        runner.parse_sweep(["train.seed=1.5"])
    cfg = C.replace(C.ci(), env={"obs": "state"}, train={"seeds": 2, "episodes": 2})
    root = str(tmp_path / "sweep")
    runner.run(cfg, root, progress=False, plot=False, sweep={"train.seed": (0, 7)})
    points = {0: _metrics(os.path.join(root, "seed=0"))}
    for seed in (7,):  # one run alone: its compile is most of the test
        alone = str(tmp_path / f"alone{seed}")
        runner.run(C.replace(cfg, train={"seed": seed}), alone, progress=False, plot=False)
        point = os.path.join(root, f"seed={seed}")
        with open(os.path.join(point, "config.json")) as f:
            assert json.load(f)["train"]["seed"] == seed
        points[seed] = _metrics(point)
        for a, b in zip(_metrics(alone), points[seed], strict=True):
            for k in ("episode", "seed", "env_steps", "success", "return_ext"):
                assert a[k] == b[k], (seed, k, a[k], b[k])
            for k in ("critic_loss", "actor_loss", "model_loss", "model_error"):
                x, y = float(a[k]), float(b[k])
                assert abs(x - y) <= 1e-5 * max(1.0, abs(x)), (seed, k, x, y)
    assert [r["critic_loss"] for r in points[0]] != [r["critic_loss"] for r in points[7]]


def test_a_one_valued_choice_sweep_runs_that_value_not_the_base(tmp_path):
    """`--sweep agent.algo=ddpg` on a cacla+cmc base is not mixed; its program is DDPG's."""
    cfg = C.replace(C.ci(), env={"obs": "state"}, train={"seeds": 1, "episodes": 2})
    root, alone = str(tmp_path / "sweep"), str(tmp_path / "alone")
    runner.run(cfg, root, progress=False, plot=False, sweep={"agent.algo": ("ddpg",)})
    runner.run(C.with_algo(cfg, "ddpg"), alone, progress=False, plot=False)
    a, b = _metrics(alone), _metrics(os.path.join(root, "ddpg"))
    assert [r["planner_fraction"] for r in b] == [r["planner_fraction"] for r in a]
    for ra, rb in zip(a, b, strict=True):
        ra.pop("wall_s"), rb.pop("wall_s")
        assert ra == rb


def test_a_sweep_resumes_to_the_rows_of_an_uninterrupted_one_and_refuses_another_grid(tmp_path):
    cfg = C.replace(C.ci(), env={"obs": "state"}, train={"seeds": 1, "episodes": 4})
    sweep = {"cmc.plan_lr": (0.01, 1.0)}
    straight, split = str(tmp_path / "straight"), str(tmp_path / "split")
    runner.run(cfg, straight, progress=False, plot=False, sweep=sweep)
    half = C.replace(cfg, train={"episodes": 2})
    runner.run(half, split, progress=False, plot=False, sweep=sweep)
    with pytest.raises(runner.RunError, match="the sweep is"):
        runner.run(cfg, split, resume=True, progress=False, sweep={"cmc.plan_lr": (0.5,)})
    runner.run(cfg, split, resume=True, progress=False, plot=False)  # the saved grid
    for name, _ in runner.sweep_variants(cfg, sweep):
        a, b = _metrics(os.path.join(straight, name)), _metrics(os.path.join(split, name))
        assert len(a) == len(b) == 4
        for ra, rb in zip(a, b, strict=True):
            ra.pop("wall_s"), rb.pop("wall_s")
            assert ra == rb


def test_the_first_lines_name_the_device_the_compile_and_a_cpu_pixel_runs_cost():
    cpu = jax.devices("cpu")[0]
    lines = runner._first_lines(C.fast(), 5, cpu)
    assert "on cpu" in lines[0].lower() and "compiles" in lines[0]
    assert any("pixels on a CPU" in line and "--obs state" in line for line in lines)
    # A state run, or the tiny ci preset, gets no warning.
    assert len(runner._first_lines(C.replace(C.fast(), env={"obs": "state"}), 5, cpu)) == 1
    assert len(runner._first_lines(C.ci(), 2, cpu)) == 1
    # A sweep names what it sweeps, not the base config's value.
    sweep = {"agent.algo": C.ALGOS, "env.reward": ("dense", "sparse"), "cmc.plan_lr": (0.1, 1.0)}
    (line,) = runner._first_lines(C.ci(), 40, cpu, sweep)
    assert "reach dense/sparse" in line and "ddpg/cacla/ddpg+cmc/cacla+cmc" in line, line
    assert "cmc.plan_lr=0.1,1.0" in line


def test_the_runner_traces_the_episode_program_once_over_chunks_and_checkpoints(
    tmp_path, monkeypatch, fresh_programs
):
    """The path the runner really uses (chunks, the time-limit prediction, checkpoints, the
    metrics' host transfer) must not retrace: each retrace is a recompile (10-60 s a chunk)."""
    traces = []
    real = train.Program.run_episode

    def counted(self, state):
        traces.append(None)  # runs once per trace, never per call
        return real(self, state)

    monkeypatch.setattr(train.Program, "run_episode", counted)
    cfg = C.replace(
        C.ci(),
        env={"obs": "state"},
        train={"seeds": 2, "episodes": 6, "episodes_per_chunk": 2, "checkpoint_every": 2},
    )
    runner.run(cfg, str(tmp_path / "run"), progress=False, plot=False, time_limit_s=1e6)
    assert len(traces) == 1
    assert len(_metrics(str(tmp_path / "run"))) == 12


# -- loggers --------------------------------------------------------------------------------------
@pytest.mark.parametrize("logger", ["tensorboard", "wandb"])
def test_logger_writes_its_files(logger, tmp_path, monkeypatch):
    pytest.importorskip({"tensorboard": "tensorboardX", "wandb": "wandb"}[logger])
    # No network here, and none needed: the run is offline whatever the environment says.
    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.setenv("WANDB_SILENT", "true")
    cfg = C.replace(C.ci(), env={"obs": "state"})  # the trace-count test's program
    out = str(tmp_path / logger)
    runner.run(cfg, out, logger=logger, progress=False, plot=False)
    rows = _rows(out)
    assert len(rows) == 2 * 2 and all(np.isfinite(float(v)) for r in rows for v in r.values())
    if logger == "tensorboard":
        events = glob.glob(os.path.join(out, "tb", "events.out.tfevents.*"))
        assert events and os.path.getsize(events[0]) > 0
    else:
        found = glob.glob(os.path.join(out, "wandb", "offline-run-*"))
        (log,) = glob.glob(os.path.join(found[0], "run-*.wandb"))
        with open(log, "rb") as f:
            records = f.read()
        # The run's record log holds the resolved config and the logged scalars.
        assert b"cacla" in records and b"seed0/return_ext" in records


def test_replays_that_would_not_fit_the_device_are_refused_before_anything_runs(
    tmp_path, monkeypatch
):
    """The runs' replays against the device's memory: ci reach state, 500 slots of an n-float
    state, 3 actions, reward, extrinsic reward and discount (float32) and a valid flag, plus
    the ring's two int32 counters: 500 x (4 n + 12 + 13) + 8 bytes a run by hand, as the
    program allocates it. 2 seeds refused where that is over 90% of the limit (before any
    metrics), allowed under it; split over devices by the most on one. No limit: no check."""
    cfg = C.replace(_cfg(obs="state"), agent={"replay_capacity": 500})
    program = train.make_program(cfg)
    per_run = 500 * (4 * program.obs_spec.shape[0] + 4 * 3 + 13) + 8
    ring = jax.eval_shape(lambda: program.init(jax.random.PRNGKey(0))).replay
    assert sum(x.size * x.dtype.itemsize for x in jax.tree.leaves(ring)) == per_run
    monkeypatch.setattr(runner, "device_memory_limit", lambda: int(2 * per_run / 0.9) - 1)
    with pytest.raises(runner.RunError, match="2 runs' replays need .* agent.replay_capacity"):
        runner.run(cfg, str(tmp_path / "big"), progress=False, plot=False)
    assert not os.path.exists(tmp_path / "big" / "metrics.csv")
    monkeypatch.setattr(runner, "device_memory_limit", lambda: int(2 * per_run / 0.9) + 1)
    runner.check_replays_fit(program, 2)  # just under: runs
    runner.check_replays_fit(program, 4, devices=2)  # 2 a device
    with pytest.raises(runner.RunError, match="5 runs' replays"):
        runner.check_replays_fit(program, 5, devices=2)  # 3 on one of the two
    monkeypatch.setattr(runner, "device_memory_limit", lambda: None)
    runner.check_replays_fit(program, 10**6)


def test_unknown_logger_is_refused(tmp_path):
    with pytest.raises(runner.RunError, match="unknown logger 'mlflow'"):
        runner._Loggers(str(tmp_path), [], "mlflow", ())


def test_a_figure_of_many_runs_has_one_legend_beside_its_panels(tmp_path, monkeypatch):
    """A one-program study plots 32 runs: one legend per panel collapsed the axes to nothing
    (matplotlib's "constrained_layout not applied" warning)."""
    import warnings

    from cmc_jax import plotting

    dirs = []
    for i in range(plotting.MANY_RUNS + 2):
        d = tmp_path / f"run{i}"
        d.mkdir()
        lines = ["episode,seed,return_ext,success"]
        lines += [f"{e},{s},{-e * (i + 1) / 10},{(e + s) % 2}" for e in (1, 2, 3) for s in (0, 1)]
        (d / "metrics.csv").write_text("\n".join(lines) + "\n")
        dirs.append(str(d))
    legends = []
    real = plotting.plt.Figure.legend
    monkeypatch.setattr(
        plotting.plt.Figure,
        "legend",
        lambda self, *a, **k: legends.append(a) or real(self, *a, **k),
    )
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        png = plotting.learning_curves(dirs, str(tmp_path / "many.png"))
    assert os.path.getsize(png) > 10_000
    ((handles, names),) = legends  # one figure legend, naming every run
    assert len(handles) == len(dirs) and names == [f"run{i}" for i in range(len(dirs))]


def test_the_first_line_and_run_info_name_a_pixel_runs_resolved_convs():
    import types

    gpu = types.SimpleNamespace(platform="gpu", device_kind="NVIDIA H100 80GB HBM3")
    cpu = jax.devices("cpu")[0]
    authors = C.replace(C.authors(), env={"obs": "pixels"})
    assert "(gpu), bfloat16 convs packed by 2;" in runner._first_lines(authors, 20, gpu)[0]
    assert "(cpu), float32 convs;" in runner._first_lines(authors, 20, cpu)[0]
    assert "(gpu), bfloat16 convs;" in runner._first_lines(C.fast(), 5, gpu)[0]  # stride 2
    assert "convs" not in runner._first_lines(C.replace(authors, env={"obs": "state"}), 5, gpu)[0]
    fixed = C.replace(authors, agent={"compute_dtype": "float32", "conv_pack": 1})
    assert "(gpu), float32 convs;" in runner._first_lines(fixed, 20, gpu)[0]


def test_run_info_names_pallas_settings_only_where_a_conv_form_is_pallas(monkeypatch):
    """run_info.json names pallas_conv's tracing settings (module settings, not config fields,
    whose defaults have changed the rows at bf16 rounding) where the learning or acting convs
    are in Pallas's form, as they are now: a later flip of a setting is not the saved value."""
    import types

    from cmc_jax import pallas_conv

    gpu = types.SimpleNamespace(platform="gpu", device_kind="NVIDIA H100 80GB HBM3")
    cpu = jax.devices("cpu")[0]
    fast = C.replace(C.fast(), env={"obs": "pixels"})
    info = runner.run_info(fast, fast, gpu)
    assert info["conv_form"] == "pallas" and info["device"] == "NVIDIA H100 80GB HBM3"
    assert info["pallas"] == pallas_conv.settings() and "pair" in info["pallas"]
    monkeypatch.setattr(pallas_conv, "PAIR", not pallas_conv.PAIR)
    assert runner.run_info(fast, fast, gpu)["pallas"]["pair"] == pallas_conv.PAIR
    assert info["pallas"]["pair"] != pallas_conv.PAIR
    # authors: XLA's learning convs, Pallas's acting encoder on a GPU
    authors = C.replace(C.authors(), env={"obs": "pixels"})
    info = runner.run_info(authors, authors, gpu)
    assert (info["conv_form"], info["act_conv_form"]) == ("xla", "pallas") and "pallas" in info
    assert "pallas" not in runner.run_info(fast, fast, cpu)  # XLA's convs on a CPU
    state = C.replace(fast, env={"obs": "state"})
    assert "pallas" not in runner.run_info(state, state, gpu) and "convs" not in runner.run_info(
        state, state, gpu
    )
    # grasp's host threads, where its physics is the host's: what 'auto' resolved to
    host = C.replace(C.ci(), env={"task": "grasp", "impl": "mujoco"})
    assert runner.run_info(host, host, cpu)["physics_threads"] == 1
    assert runner.run_info(host, host, gpu)["physics_threads"] == min(8, os.cpu_count() or 1)
    assert "physics_threads" not in runner.run_info(state, state, gpu)
