"""--resume continues the run in --out unchanged: flags that would change it are refused, and a run
killed by SIGKILL in the middle of a checkpoint write resumes to the rows of an uninterrupted run.

Every run here is the ci preset's reach CACLA+CMC with state observations (2 seeds, T = 10), so
the tests share one compiled episode.
"""

import csv
import dataclasses
import json
import os
import shutil
import signal
import subprocess
import sys
import time

import jax
import pytest

from cmc_jax import config as C
from cmc_jax import networks, runner, runs, train
from cmc_jax.checkpoint import Checkpointer
from cmc_jax.cmc import planner
from experiments import run

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _argv(out, episodes):
    return (
        f"--preset ci --obs state --task reach --algo cacla+cmc --episodes {episodes} "
        f"--out {out} --no-progress"
    ).split()


def _rows(out):
    with open(os.path.join(out, "metrics.csv"), newline="") as f:
        return list(csv.DictReader(f))


def _files(out):
    """Every file of a run directory with its bytes: what a refused resume must leave alone."""
    found = {}
    for root, _, names in os.walk(out):
        for name in names:
            path = os.path.join(root, name)
            with open(path, "rb") as f:
                found[os.path.relpath(path, out)] = f.read()
    return found


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished 2-episode run (tests that resume it work on a copy)."""
    out = str(tmp_path_factory.mktemp("resume") / "run")
    run.main(_argv(out, 2))
    return out


@pytest.mark.parametrize(
    "flags, field, was, given",
    [
        ("--task grasp", "env.task", "'reach'", "'grasp'"),
        ("--algo cacla", "cmc.enabled", "True", "False"),
        ("--config.agent.actor ddpg", "agent.actor", "'cacla'", "'ddpg'"),
        ("--seeds 3", "train.seeds", "2", "3"),
        ("--config.cmc.horizon 5", "cmc.horizon", "3", "5"),
        ("--config.train.seed 7", "train.seed", "0", "7"),
    ],
)
def test_a_flag_that_changes_the_run_is_refused_before_any_work(finished, flags, field, was, given):
    before = _files(finished)
    with pytest.raises(SystemExit) as e:
        run.main(["--resume", "--out", finished, *flags.split()])
    path = os.path.join(finished, "config.json")
    # A string code: the process prints it and exits with status 1.
    assert e.value.code == (
        f"error: --resume: {field} is {was} in {path} but {given} was given; "
        "drop the flag or start a new run"
    )
    assert _files(finished) == before


def test_the_new_users_command_exits_non_zero_naming_every_change(finished):
    before = _files(finished)
    proc = subprocess.run(
        [sys.executable, "-m", "experiments.run", "--resume", "--out", finished]
        + ["--task", "grasp", "--algo", "ddpg", "--seeds", "3"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 1, proc.stderr[-2000:]
    err = proc.stderr.strip().splitlines()[-1]
    for change in (
        "env.task is 'reach'",
        "but 'grasp' was given",
        "agent.actor is 'cacla'",
        "but 'ddpg' was given",
        "cmc.enabled is True",
        "but False was given",
        "train.seeds is 2",
        "but 3 was given",
    ):
        assert change in err, err
    assert _files(finished) == before


def test_a_preset_that_changes_the_run_is_refused_naming_it(finished):
    before = _files(finished)
    with pytest.raises(SystemExit) as e:
        run.main(["--resume", "--out", finished, "--preset", "fast"])
    msg = e.value.code
    assert msg.startswith("error: --resume: --preset fast changes"), msg
    assert "env.obs 'state' -> 'pixels'" in msg and "env.episode_length 10 -> 50" in msg, msg
    # The run's total is no change: a preset's episodes only extend (or keep) the run.
    assert "train.episodes " not in msg
    assert msg.endswith("drop --preset or start a new run")
    assert _files(finished) == before


def test_only_host_settings_change_and_the_run_goes_on_where_it_stopped(finished, tmp_path):
    out = str(tmp_path / "run")
    shutil.copytree(finished, out)
    before = _rows(out)
    saved = runner.load_config(os.path.join(out, "config.json"))
    # No --preset and no --obs (their defaults are fast and pixels: a default must not count as
    # a change); the same task, algo, seeds and preset again (the run's values: no change).
    run.main(
        ["--resume", "--out", out, "--episodes", "4", "--time-limit", "600", "--no-progress"]
        + ["--config.train.checkpoint-every", "2", "--config.train.episodes-per-chunk", "2"]
        + ["--task", "reach", "--algo", "cacla+cmc", "--seeds", "2"]
    )
    after = _rows(out)
    assert after[: len(before)] == before
    assert [(r["episode"], r["seed"]) for r in after[len(before) :]] == [
        ("3", "0"),
        ("3", "1"),
        ("4", "0"),
        ("4", "1"),
    ]
    resumed = runner.load_config(os.path.join(out, "config.json"))
    assert resumed == C.replace(
        saved, train={"episodes": 4, "checkpoint_every": 2, "episodes_per_chunk": 2}
    )
    assert Checkpointer(os.path.join(out, "checkpoints")).latest() == 4
    # The run's own preset and obs passed again are no change either, and the preset's episodes
    # (2) do not shrink the run's total.
    run.main(["--resume", "--out", out, *_argv(out, 4)[:4]])
    assert runner.load_config(os.path.join(out, "config.json")) == resumed
    assert _rows(out) == after


def test_a_resume_runs_the_compiled_episode_of_the_fresh_run(tmp_path):
    """A restored state comes committed to its device; the fresh one must be too, or the resume
    is a second jit cache entry and compiles the episode again (in memory and on disk)."""
    cfg = C.replace(C.ci(), env={"obs": "state"}, train={"episodes": 1})
    episode_fn = runs.episode_fn(train.make_program(cfg), 1, cfg.train.seed_axis)
    out = str(tmp_path / "run")
    runner.run(cfg, out, progress=False, plot=False)
    compiled = episode_fn._cache_size()
    runner.run(C.replace(cfg, train={"episodes": 2}), out, resume=True, progress=False, plot=False)
    assert episode_fn._cache_size() == compiled


def test_a_run_committed_as_metrics_csv_gz_resumes_with_all_its_rows(tmp_path):
    """Long runs are committed compacted (metrics.csv.gz, 4 significant digits, no csv); resuming
    one must keep its rows, not start a metrics.csv at the checkpoint's episode."""
    from cmc_jax import plotting

    cfg = C.replace(C.ci(), env={"obs": "state"}, train={"episodes": 2})
    straight, out = str(tmp_path / "straight"), str(tmp_path / "run")
    runner.run(C.replace(cfg, train={"episodes": 3}), straight, progress=False, plot=False)
    runner.run(cfg, out, progress=False, plot=False)
    plotting.compact_metrics(out)
    runner.run(C.replace(cfg, train={"episodes": 3}), out, resume=True, progress=False, plot=False)
    a, b = _rows(straight), _rows(out)
    assert [r["episode"] for r in b] == [r["episode"] for r in a] == ["1", "1", "2", "2", "3", "3"]
    for ra, rb in zip(a, b, strict=True):
        for k in ra:
            if k != "wall_s":  # the kept rows are the compacted ones: 4 significant digits
                assert float(rb[k]) == pytest.approx(float(ra[k]), rel=1e-3, abs=1e-12), k
    # The rows after the resume are the run's own, at full precision.
    assert a[-1] == {**b[-1], "wall_s": a[-1]["wall_s"]}


def test_runner_refuses_a_changed_config_on_resume(finished):
    saved = runner.load_config(os.path.join(finished, "config.json"))
    before = _files(finished)
    with pytest.raises(runner.RunError, match=r"env\.reward is 'sparse' .* but 'dense' was given"):
        runner.run(C.replace(saved, env={"reward": "dense"}), finished, resume=True, plot=False)
    assert _files(finished) == before


def test_algo_all_resumes_the_sweep_from_its_own_config(tmp_path):
    """--algo all is one program (a sweep over agent.algo): its config.json sits in --out and a
    resume reads the flags on top of it."""
    saved = C.replace(C.with_algo(C.ci(), "ddpg"), env={"obs": "state"})
    with open(tmp_path / "config.json", "w") as f:
        json.dump(runner.config_to_dict(saved), f)
    argv = ["--resume", "--algo", "all", "--out", str(tmp_path)]
    assert run.resume_config(argv, run.parse(argv)) == saved
    argv += ["--seeds", "3"]
    given = run.resume_config(argv, run.parse(argv))
    with pytest.raises(runner.RunError, match="train.seeds is 2 .* but 3 was given"):
        runner.check_resume(saved, given, "config.json")


def test_a_run_saved_before_plan_unroll_auto_resumes_where_auto_means_its_value():
    # Studies and reproductions rebuild their config from the preset: 'auto' today, where the
    # runs they resume saved False. On this CPU 'auto' is the loops (False): the same program.
    given = C.ci()
    here = planner.resolve_unroll("auto")
    runner.check_resume(C.replace(given, cmc={"plan_unroll": here}), given, "config.json")
    with pytest.raises(runner.RunError, match=r"cmc\.plan_unroll is .* but 'auto' was given"):
        runner.check_resume(C.replace(given, cmc={"plan_unroll": not here}), given, "config.json")
    with pytest.raises(runner.RunError, match=r"cmc\.plan_unroll is 'auto' .* but False"):
        runner.check_resume(given, C.replace(given, cmc={"plan_unroll": False}), "config.json")


def test_a_host_physics_run_resumes_on_any_thread_count():
    # impl 'mujoco''s rows are the same for every physics_threads (tests/test_grasp.py): a run
    # saved with 1 (the default before 'auto') resumes under 'auto' or 8
    given = C.replace(C.ci(), env={"task": "grasp", "impl": "mujoco"})
    assert given.env.physics_threads == "auto"
    for saved in (1, 8):
        runner.check_resume(C.replace(given, env={"physics_threads": saved}), given, "c")
    with pytest.raises(runner.RunError, match=r"env\.impl is 'jax'"):  # a change that is one
        runner.check_resume(C.replace(given, env={"impl": "jax"}), given, "c")


def test_a_run_saved_before_the_convs_auto_resumes_where_auto_means_its_values():
    # The same for the convs: 9 committed runs saved float32 and conv_pack 1, which 'auto'
    # resolves to on this CPU; the other values are another program here, refused.
    given = C.ci()
    assert (given.agent.compute_dtype, given.agent.conv_pack) == ("auto", "auto")
    dtype, pack = networks.conv_settings(given.agent, C.image_shape(given.env))
    same = C.replace(given, agent={"compute_dtype": dtype, "conv_pack": pack})
    runner.check_resume(same, given, "config.json")
    other_dtype = "bfloat16" if dtype == "float32" else "float32"
    with pytest.raises(runner.RunError, match=r"agent\.compute_dtype is .* but 'auto' was given"):
        runner.check_resume(C.replace(same, agent={"compute_dtype": other_dtype}), given, "c")
    with pytest.raises(runner.RunError, match=r"agent\.conv_pack is 4 .* but 'auto' was given"):
        runner.check_resume(C.replace(same, agent={"conv_pack": 4}), given, "c")
    # conv_s2d: a config.json from before the fields reads back as False (computed without it),
    # which 'auto' means on this CPU; True is refused here
    saved = runner.config_from_dict(
        {
            k: {f: v for f, v in d.items() if f not in ("conv_s2d", "act_conv_form", "conv_form")}
            for k, d in runner.config_to_dict(same).items()
        }
    )
    assert saved.agent.conv_s2d is False
    runner.check_resume(saved, given, "c")
    with pytest.raises(runner.RunError, match=r"agent\.conv_s2d is True .* but 'auto' was given"):
        runner.check_resume(C.replace(same, agent={"conv_s2d": True}), given, "c")
    # act_conv_form: from before the field, 'encoder' (XLA's convs on this CPU, what 'auto'
    # means here); a run that acted in another form is refused
    assert saved.agent.act_conv_form == "encoder"
    runner.check_resume(C.replace(same, agent={"act_conv_form": "xla"}), given, "c")
    with pytest.raises(runner.RunError, match=r"act_conv_form is 'pallas' .* but 'auto' was"):
        runner.check_resume(C.replace(same, agent={"act_conv_form": "pallas"}), given, "c")
    # conv_form: from before the field, 'xla' (what 'auto' means on this CPU); a run that
    # learned in Pallas's form is refused ('auto' would resume it in XLA's here)
    assert saved.agent.conv_form == "xla"
    runner.check_resume(C.replace(same, agent={"conv_form": "xla"}), given, "c")
    with pytest.raises(runner.RunError, match=r"agent\.conv_form is 'pallas' .* but 'auto' was"):
        runner.check_resume(C.replace(same, agent={"conv_form": "pallas"}), given, "c")


@dataclasses.dataclass(frozen=True)
class _Section:
    old: int = 1
    added_later: tuple[int, ...] = (1,)


@dataclasses.dataclass(frozen=True)
class _Config:
    env: _Section = _Section()
    train: _Section = _Section()


def test_the_check_reads_the_fields_from_the_dataclasses():
    """A field added to a config section tomorrow is compared without being listed anywhere."""
    changed = _Config(env=_Section(added_later=(1, 2)), train=_Section(old=2))
    assert runner.config_diff(_Config(), _Config()) == []
    assert runner.config_diff(_Config(), changed) == [
        ("env.added_later", (1,), (1, 2)),
        ("train.old", 1, 2),
    ]


def test_every_resumable_field_is_a_config_field():
    cfg = C.Config()
    leaves = {
        f"{s.name}.{f.name}"
        for s in dataclasses.fields(cfg)
        for f in dataclasses.fields(getattr(cfg, s.name))
    }
    assert leaves >= runner.RESUMABLE_FIELDS, runner.RESUMABLE_FIELDS - leaves


def _kill_during_a_save(proc, ckpt_dir, after, deadline):
    """SIGKILL `proc` as soon as orbax's temporary folder of a checkpoint past episode `after`
    appears; the episode of that checkpoint (None if the run ended first)."""
    while proc.poll() is None and time.monotonic() < deadline:
        names = os.listdir(ckpt_dir) if os.path.isdir(ckpt_dir) else []
        steps = [int(n.split(".")[0]) for n in names if ".orbax-checkpoint-tmp" in n]
        if steps and max(steps) > after:
            proc.send_signal(signal.SIGKILL)
            proc.wait()
            return max(steps)
        time.sleep(0.001)
    proc.kill()
    proc.wait()
    return None


@pytest.mark.skipif(not hasattr(signal, "SIGKILL"), reason="no SIGKILL on this platform")
def test_sigkill_during_a_checkpoint_write_resumes_to_the_uninterrupted_rows(tmp_path):
    """A real training process, killed while orbax writes a checkpoint (its temporary folder is
    there for the tenths of a second a save takes; it is polled every ms), then resumed. The
    fake leftover folder of test_train's test_resume_drops_rows_after_the_last_checkpoint is what
    this kill really leaves."""
    episodes = 6
    out = str(tmp_path / "killed")
    ckpt_dir = os.path.join(out, "checkpoints")
    env = {
        **os.environ,
        "PYTHONPATH": REPO,
        # The compile cache of the tests (conftest.py), so that the child compiles once ever.
        "JAX_COMPILATION_CACHE_DIR": jax.config.jax_compilation_cache_dir,
        "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0.5",
    }
    deadline = time.monotonic() + 240
    # The ci preset saves after every episode. A kill that lands just after the rename completed
    # the save misses the write: then the run is resumed and killed again at a later save.
    killed, complete = None, 2
    for attempt in range(3):
        with open(tmp_path / f"child{attempt}.log", "w") as log:
            proc = subprocess.Popen(
                [sys.executable, "-m", "experiments.run", *_argv(out, episodes)]
                + (["--resume"] if attempt else []),
                cwd=REPO,
                env=env,
                stdout=log,
                stderr=subprocess.STDOUT,
            )
            step = _kill_during_a_save(proc, ckpt_dir, complete, deadline)
        assert step is not None, (tmp_path / f"child{attempt}.log").read_text()[-3000:]
        complete = max(int(n) for n in os.listdir(ckpt_dir) if n.isdigit())
        if complete < step:
            killed = step
            break
    assert killed is not None, "every kill landed after its save had completed"
    # Orbax's half-written folder is left behind and the latest complete checkpoint is the one
    # before it, while metrics.csv already holds the killed episode's rows.
    assert any(n.startswith(f"{killed}.orbax-checkpoint-tmp") for n in os.listdir(ckpt_dir))
    ckpt = Checkpointer(ckpt_dir)
    assert ckpt.latest() == complete == killed - 1
    ckpt.close()
    assert max(int(r["episode"]) for r in _rows(out)) == killed

    run.main([*_argv(out, episodes), "--resume"])
    straight = str(tmp_path / "straight")
    run.main(_argv(straight, episodes))
    a, b = _rows(straight), _rows(out)
    assert [(r["episode"], r["seed"]) for r in a] == [(r["episode"], r["seed"]) for r in b]
    assert len(a) == episodes * 2
    for ra, rb in zip(a, b, strict=True):
        for k in ("env_steps", "success", "return_ext", "planner_fraction"):
            assert ra[k] == rb[k], (k, ra, rb)
        for k in ("critic_loss", "actor_loss", "rec_loss", "model_loss", "model_error", "lp"):
            x, y = float(ra[k]), float(rb[k])
            assert abs(x - y) <= 1e-5 * max(abs(x), 1e-12), (k, ra, rb)


def _cfg(algo="cacla+cmc", episodes=2, **env):
    return C.with_algo(C.replace(C.ci(), env=env, train={"episodes": episodes}), algo)


@pytest.mark.xdist_group("ci_pixels")  # test_train's CACLA+CMC pixel program, compiled once
def test_resume_reproduces_the_uninterrupted_rows(tmp_path):
    """A pixel run (its replay of frames in the checkpoint) stopped after episode 1 and resumed
    gives the rows of the run that did not stop: episode 2 learns from the restored replay, keys
    and optimiser states (ci learns from step 8 of episode 1 on)."""
    cfg2 = _cfg(episodes=2)
    straight = str(tmp_path / "straight")
    runner.run(cfg2, straight, progress=False, plot=False)
    split = str(tmp_path / "split")
    runner.run(_cfg(episodes=1), split, progress=False, plot=False)
    runner.run(cfg2, split, resume=True, progress=False, plot=False)
    a, b = _rows(straight), _rows(split)
    assert len(a) == len(b) == 4
    for ra, rb in zip(a, b, strict=True):
        ra.pop("wall_s"), rb.pop("wall_s")
        assert ra == rb
    # run_info.json names the convs and planner the run computed with ('auto' resolved on this
    # CPU: fp32 unpacked convs, the planner's loops)
    with open(os.path.join(split, "run_info.json")) as f:
        info = json.load(f)
    assert info["convs"] == {"compute_dtype": "float32", "conv_pack": 1}
    assert info["plan_unroll"] is False and info["conv_s2d"] is False
    assert info["act_conv_form"] == "xla" and info["conv_form"] == "xla"


def test_resume_drops_rows_after_the_last_checkpoint(tmp_path):
    out = str(tmp_path / "run")
    # State observations: test_resume_reproduces_the_uninterrupted_rows resumes a pixel run.
    cfg = C.replace(_cfg(episodes=3, obs="state"), train={"checkpoint_every": 2})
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


def test_no_checkpoint_writes_the_same_rows_and_no_checkpoints_and_refuses_a_resume(
    finished, tmp_path
):
    out = str(tmp_path / "run")
    run.main([*_argv(out, 2), "--no-checkpoint"])

    def learned(rows):
        return [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]

    assert learned(_rows(out)) == learned(_rows(finished))
    assert not os.path.exists(os.path.join(out, "checkpoints"))
    before = _files(out)
    with pytest.raises(SystemExit, match="has no checkpoints/.*cannot go on"):
        run.main(["--resume", *_argv(out, 4)])
    assert _files(out) == before
