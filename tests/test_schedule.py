"""The two readings' learning schedules (per time step, per episode), the target update, every
preset on both tasks and observation types, and per-run values (a sweep) inside one program."""

import csv
import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cmc_jax import config as C
from cmc_jax import replay, runner, train


def _leaves_close(a, b, rtol=1e-6, atol=1e-7):
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=rtol, atol=atol)


def _state_after_one_episode(cfg):
    """One run (no seed axis) after one episode, its replay holding T transitions."""
    prog = train.make_program(cfg)
    state, _ = jax.jit(prog.run_episode)(prog.init(jax.random.PRNGKey(0)))
    return prog, state


def test_per_step_phase_moves_the_targets_exactly_once_after_its_updates():
    """Algorithm 1 lines 25-26: U actor-critic updates, then theta' <- tau theta + (1-tau) theta'
    once, whatever U is."""
    cfg = C.replace(C.ci(), env={"obs": "state"}, agent={"updates_per_step": 3})
    prog, state = _state_after_one_episode(cfg)
    new, _ = jax.jit(prog._learn)(state, jax.random.PRNGKey(7))
    tau = cfg.agent.tau
    assert int(new.agent.steps) - int(state.agent.steps) == 3
    online = new.agent.params.replace(decoder=None)
    expected = jax.tree.map(lambda t, o: tau * o + (1 - tau) * t, state.agent.target_params, online)
    _leaves_close(new.agent.target_params, expected)
    # The old reading (after every gradient step) moves them three times: a different target.
    old = C.replace(cfg, agent={"target_update": "per_gradient_step"})
    prog_old, state_old = _state_after_one_episode(old)
    new_old, _ = jax.jit(prog_old._learn)(state_old, jax.random.PRNGKey(7))
    online_old = new_old.agent.params.replace(decoder=None)
    once = jax.tree.map(
        lambda t, o: tau * o + (1 - tau) * t, state_old.agent.target_params, online_old
    )
    diffs = [
        float(jnp.max(jnp.abs(x - y)))
        for x, y in zip(
            jax.tree.leaves(once), jax.tree.leaves(new_old.agent.target_params), strict=True
        )
    ]
    assert max(diffs) > 1e-7


def test_authors_phase_is_critic_steps_then_actor_steps_on_one_minibatch_then_targets():
    """The authors' phase by hand: ONE minibatch; U critic steps, A actor steps, model steps on
    it; one target update."""
    cfg = C.replace(C.tiny(C.authors()), env={"obs": "state"})
    a = cfg.agent
    prog, state = _state_after_one_episode(cfg)
    key = jax.random.PRNGKey(3)
    new, losses = jax.jit(prog._learn)(state, key)

    _, _, _, k_one = jax.random.split(key, 4)
    batch = replay.sample(state.replay, k_one, a.batch_size)
    agent = prog.agent
    s = state.agent
    for _ in range(a.updates_per_step):
        s, m_c = agent.update_critic(s, batch)
    for _ in range(a.actor_updates):
        s, m_a = agent.update_actor(s, batch)
    s = agent.update_targets(s, a.tau)
    _leaves_close(new.agent, s, rtol=1e-5, atol=1e-6)
    assert int(new.agent.steps) == int(state.agent.steps) + a.updates_per_step
    assert float(losses["actor_loss"]) > 0 and float(losses["model_loss"]) > 0


def test_authors_schedule_learns_once_per_episode_from_the_first_one_on():
    """No warm-up: the phase after episode 1 already trains; the steps inside an episode do not
    (the model that rates them is the one of the episode's start, as in their code)."""
    cfg = C.replace(C.tiny(C.authors()), env={"obs": "state"})
    prog = train.make_program(cfg)
    run = jax.jit(prog.run_episode)
    s0 = prog.init(jax.random.PRNGKey(0))
    s1, m1 = run(s0)
    s2, _ = run(s1)
    u = cfg.agent.updates_per_step
    assert (int(s1.agent.steps), int(s2.agent.steps)) == (u, 2 * u)
    assert float(m1["critic_loss"]) > 0 and float(m1["model_loss"]) > 0
    assert not np.array_equal(
        s0.agent.target_params.critic["params"]["Dense_0"]["kernel"],
        s1.agent.target_params.critic["params"]["Dense_0"]["kernel"],
    )


PRESET_CASES = [
    ("authors", "reach", "pixels"),
    ("authors", "reach", "state"),
    ("authors", "grasp", "pixels"),
    ("authors", "grasp", "state"),
    ("paper", "reach", "state"),
    ("paper", "grasp", "state"),
]


@pytest.mark.parametrize(("preset", "task", "obs"), PRESET_CASES)
def test_each_reading_runs_on_each_task_and_observation(preset, task, obs, tmp_path):
    """ci-sized variants of both presets (paper pixels: test_train and test_grasp)."""
    cfg = C.replace(
        C.tiny(C.preset(preset)),
        env={"task": task, "obs": obs},
        train={"seeds": 1, "episodes": 2},
    )
    out = str(tmp_path / "run")
    runner.run(cfg, out, progress=False, plot=False)
    with open(f"{out}/metrics.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 2
    for r in rows:
        for k in train.METRIC_NAMES:
            assert np.isfinite(float(r[k])), (k, r)
        assert abs(float(r["r_int"])) <= 1.0
    assert float(rows[-1]["critic_loss"]) > 0 and float(rows[-1]["model_loss"]) > 0
    with open(f"{out}/config.json") as f:
        assert runner.config_from_dict(json.load(f)) == cfg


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
    swept = prog.init_seeds(0, 2, run_params=hp)
    run = jax.jit(prog.over_seeds("map"))
    for _ in range(2):
        swept, m_swept = run(swept)
    for v, alone_cfg in enumerate(configs):
        alone_prog = train.make_program(alone_cfg)
        alone = alone_prog.init_seeds(0, 2)
        alone_run = jax.jit(alone_prog.over_seeds("map"))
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


def test_config_json_from_before_the_new_fields_reads_as_what_it_ran():
    d = runner.config_to_dict(C.fast())
    for section, fields in runner.LEGACY_DEFAULTS.items():
        for name in fields:
            del d[section][name]
    old = runner.config_from_dict(d)
    assert old.cmc.plan_units == "normalised" and old.cmc.r_int_forget == 1.0
    assert old.agent.target_update == "per_gradient_step"
    assert runner.config_from_dict(runner.config_to_dict(C.fast())) == C.fast()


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
    for algo, reward, alpha in (
        ("ddpg", "dense", 0.01),
        ("cacla+cmc", "sparse", 0.01),
        ("cacla+cmc", "sparse", 3.0),
        ("cacla+cmc", "dense", 3.0),
    ):
        alone = str(tmp_path / f"{algo}_{reward}_{alpha}")
        one = C.replace(cfg, agent={"algo": algo}, env={"reward": reward}, cmc={"plan_lr": alpha})
        runner.run(one, alone, progress=False, plot=False)
        point = os.path.join(root, algo, reward, f"plan_lr={alpha:g}")
        with open(os.path.join(point, "config.json")) as f:
            assert runner.config_from_dict(json.load(f)) == one
        for a, b in zip(_metrics(alone), _metrics(point), strict=True):
            for k in ("episode", "seed", "env_steps", "success", "return_ext", "planner_fraction"):
                assert a[k] == b[k], (algo, reward, alpha, k, a[k], b[k])
            for k in train.METRIC_NAMES:
                x, y = float(a[k]), float(b[k])
                assert abs(x - y) <= 1e-5 * max(1.0, abs(x)), (algo, reward, alpha, k, x, y)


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
