"""train.py, the episode program of one run: every algo and preset runs with finite metrics, the
two readings' learning schedules (per time step, per episode) and the target update, warm-up,
the planner's diagnostics and the guard against non-finite physics. Most configs are the `ci`
preset (tiny nets, T = 10)."""

import csv
import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cmc_jax import config as C
from cmc_jax import replay, runner, runs, train
from cmc_jax.cmc import model
from experiments import bench


def _cfg(algo="cacla+cmc", episodes=2, **env):
    return C.with_algo(C.replace(C.ci(), env=env, train={"episodes": episodes}), algo)


def _rows(out):
    with open(os.path.join(out, "metrics.csv"), newline="") as f:
        return list(csv.DictReader(f))


COLUMNS = (
    "env_steps",
    "return_ext",
    "success",
    "planner_fraction",
    "plan_shift",
    "plan_gain",
    "model_error",
    "lp",
    "r_int",
    "r_int_abs",
    "critic_loss",
    "actor_loss",
    "rec_loss",
    "model_loss",
)
"""metrics.csv's metric columns before the agent named its own."""


# Each algo once; two of them from state vectors (the pixel path is the same encoder for all four,
# and each pixel program costs the suite ~20 s of compiling). One episode: ci learns from its
# step 8 on. CACLA+CMC on pixels is the program of test_resume's and test_runs' pixel runs: one
# xdist worker (make test's --dist loadgroup) compiles it once for the three.
@pytest.mark.parametrize(
    ("algo", "obs"),
    [
        ("ddpg", "pixels"),
        ("cacla", "state"),
        ("ddpg+cmc", "state"),
        pytest.param("cacla+cmc", "pixels", marks=pytest.mark.xdist_group("ci_pixels")),
    ],
)
def test_each_algo_runs_with_finite_metrics_and_distinct_seeds(algo, obs, tmp_path):
    out = str(tmp_path / algo)
    runner.run(_cfg(algo, episodes=1, obs=obs), out, progress=False, plot=False)
    rows = _rows(out)
    assert len(rows) == 1 * 2  # episodes x seeds
    # The agent's columns come from its update (Program.metric_names); results/ and the
    # experiments read these, in this order.
    assert tuple(rows[0]) == ("episode", "seed", *COLUMNS, "wall_s")
    assert train.make_program(_cfg(algo, episodes=1, obs=obs)).metric_names == COLUMNS
    for r in rows:
        for k, v in r.items():
            assert np.isfinite(float(v)), (k, r)
        assert 1 <= float(r["env_steps"]) <= 10
    # The two seeds start from different parameters, targets and noise, so they learn differently.
    s0 = [r for r in rows if r["seed"] == "0"]
    s1 = [r for r in rows if r["seed"] == "1"]
    for k in ("critic_loss", "rec_loss") if obs == "pixels" else ("critic_loss",):
        assert all(a[k] != b[k] for a, b in zip(s0, s1, strict=True)), k
    if obs == "state":  # no decoder: nothing to reconstruct
        assert all(float(r["rec_loss"]) == 0.0 for r in rows)
    # Learning started inside the first episode (warm-up is 8 transitions) and produced losses.
    assert float(rows[-1]["critic_loss"]) > 0.0
    cmc = algo.endswith("+cmc")
    assert (float(rows[-1]["model_loss"]) > 0.0) == cmc
    if not cmc:
        assert all(float(r["planner_fraction"]) == 0.0 for r in rows)
    assert os.path.exists(os.path.join(out, "config.json"))


@pytest.mark.xdist_group("ci_state_k0")  # its K = 0 run is test_plan_diag's training run
def test_planner_diagnostics_measure_the_plans_change(tmp_path):
    """A plan that does not move (K = 0 gradient steps, or steps of alpha 0) is the actor's
    proposal: no shift, no gain. K > 0 steps of alpha > 0 move it. Model-free runs log zeros.
    (State observations: the diagnostics do not depend on pixels. The alpha and algo variants
    are one sweep program, as a study runs them.)"""
    base = C.replace(C.ci(), env={"obs": "state"}, train={"episodes": 2})
    k0 = C.replace(C.with_algo(base, "cacla+cmc"), cmc={"plan_iters": 0})
    runner.run(k0, str(tmp_path / "k0"), progress=False, plot=False)
    k5 = C.replace(base, cmc={"plan_iters": 5})
    sweep = {"agent.algo": ("cacla+cmc", "cacla"), "cmc.plan_lr": (0.0, 1.0)}
    runner.run(k5, str(tmp_path / "k5"), progress=False, plot=False, sweep=sweep)
    still = [_rows(str(tmp_path / "k0"))] + [
        _rows(str(tmp_path / "k5" / v))
        for v in ("cacla+cmc/plan_lr=0", "cacla/plan_lr=0", "cacla/plan_lr=1")
    ]
    for rows in still:
        assert len(rows) == 4
        for r in rows:
            assert float(r["plan_shift"]) == 0.0 and float(r["plan_gain"]) == 0.0, r
    moved = _rows(str(tmp_path / "k5" / "cacla+cmc/plan_lr=1"))
    assert len(moved) == 4
    assert all(float(r["plan_shift"]) > 0.0 for r in moved)
    assert all(float(r["plan_gain"]) <= 1.0 for r in moved)


def test_the_acting_step_encodes_with_the_acting_encoders_form():
    """The step's phi and phi' (Program._encode1, the one place an episode acts from pixels)
    come from encode_act: with act_conv_form 'im2col' no conv of lax's is left in it, where the
    default (XLA's convs on this CPU) has the encoder's two. Traced on abstract parameters."""
    counts = {}
    for form in ("auto", "im2col"):
        cfg = C.replace(C.ci(), env={"obs": "pixels"}, agent={"act_conv_form": form})
        program = train.make_program(cfg)
        params = jax.eval_shape(program.agent.init, jax.random.PRNGKey(0)).params
        obs = jax.ShapeDtypeStruct(program.obs_spec.shape, program.obs_spec.dtype)
        jaxpr = str(jax.make_jaxpr(program._encode1)(params, obs))
        counts[form] = jaxpr.count("conv_general_dilated")
    assert counts == {"auto": len(C.ci().agent.conv_features), "im2col": 0}


def test_a_changed_kernel_setting_gets_a_new_program(monkeypatch):
    """make_program's cache is keyed by pallas_conv's tracing settings too: a process that
    flips one (an A/B of PAIR, FUSED_BIAS, ...) gets a program traced with it, not the one
    cached before; flipping it back finds that one again."""
    from cmc_jax import pallas_conv

    cfg = C.replace(C.ci(), env={"obs": "state"})
    before = train.make_program(cfg)
    assert train.make_program(cfg) is before
    monkeypatch.setattr(pallas_conv, "PAIR", not pallas_conv.PAIR)
    changed = train.make_program(cfg)
    assert changed is not before
    monkeypatch.undo()
    assert train.make_program(cfg) is before


def test_warm_up_steps_leave_agent_and_model_untouched_then_learning_starts():
    """Under lax.map the warm-up skips the updates with a cond: no parameter, optimiser state or
    target moves and the losses read 0 until the replay holds warmup_steps transitions, and the
    first episode after it does update. (Under vmap the cond is a select of both branches; the
    map-vs-vmap test above checks that the two give the same rows through a warm-up.)"""
    cfg = C.replace(
        _cfg(episodes=2, obs="state"), agent={"warmup_steps": 11}, train={"seed_axis": "map"}
    )
    prog = train.make_program(cfg)
    run = jax.jit(runs.over_seeds(prog, "map"))
    start = runs.init_seeds(prog, 0, 2)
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


def test_a_non_finite_step_ends_the_episode_keeping_the_last_finite_state():
    from flax import struct

    from cmc_jax.envs import State

    @struct.dataclass
    class Data:
        qpos: jax.Array
        qvel: jax.Array

    def state(q, obs, reward, done, success):
        return State(
            data=Data(qpos=jnp.full(3, q), qvel=jnp.zeros(3)),
            obs={"state": jnp.full(2, obs)},
            reward=jnp.asarray(reward),
            done=jnp.asarray(done),
            metrics={"success": jnp.asarray(success), "reward/dense": jnp.asarray(reward)},
            info={},
        )

    prev = state(1.0, 0.5, -0.3, 0.0, 0.0)
    good = state(2.0, 0.7, -0.2, 0.0, 1.0)
    out = train.finite_or_stop(prev, good)
    assert jax.tree.all(jax.tree.map(lambda a, b: bool(jnp.all(a == b)), out, good))
    for bad in (
        state(jnp.nan, 0.7, -0.2, 0.0, 1.0),  # the physics blew up
        state(2.0, jnp.inf, -0.2, 0.0, 1.0),  # the observation
        state(2.0, 0.7, jnp.nan, 0.0, 1.0),  # the reward
    ):
        out = jax.jit(train.finite_or_stop)(prev, bad)
        assert float(out.done) == 1.0 and float(out.metrics["success"]) == 0.0
        np.testing.assert_array_equal(out.data.qpos, prev.data.qpos)
        np.testing.assert_array_equal(out.obs["state"], prev.obs["state"])
        assert float(out.reward) == float(out.metrics["reward/dense"]) == float(prev.reward)


def _leaves_close(a, b, rtol=1e-6, atol=1e-7):
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=rtol, atol=atol)


def _state_after_one_episode(cfg):
    """One run (no seed axis) after one episode, its replay holding T transitions."""
    prog = train.make_program(cfg)
    state, _ = jax.jit(prog.run_episode)(prog.init(jax.random.PRNGKey(0)))
    return prog, state


def test_an_unrolled_planner_trains_the_same_run():
    """cmc.plan_unroll writes the planner's loops out (a GPU speed knob): an episode of a
    CACLA+CMC run ends in the same state and metrics, the plan's diagnostics (computed every
    step, whichever acts) included, to float rounding."""
    cfg = C.replace(_cfg(obs="state"), cmc={"plan_lr": 1.0})
    states, rows = [], []
    for unroll in (False, True):
        prog = train.make_program(C.replace(cfg, cmc={"plan_unroll": unroll}))
        state, m = jax.jit(prog.run_episode)(prog.init(jax.random.PRNGKey(0)))
        states.append(state)
        rows.append(m)
    assert float(rows[0]["plan_shift"]) > 0.0 and float(rows[0]["plan_gain"]) != 0.0
    _leaves_close(rows[1], rows[0], rtol=1e-5, atol=1e-6)
    _leaves_close(states[1].agent.params, states[0].agent.params, rtol=1e-5, atol=1e-6)


def test_per_step_phase_moves_the_targets_exactly_once_after_its_updates():
    """Algorithm 1 lines 25-26: U actor-critic updates, then theta' <- tau theta + (1-tau) theta'
    once, whatever U is. Both readings' phases learn from the same state (the update count and
    the target rule shape the phase only, not the state it starts from)."""
    base = C.replace(C.ci(), env={"obs": "state"})
    cfg = C.replace(base, agent={"updates_per_step": 3})
    _, state = _state_after_one_episode(base)
    prog = train.make_program(cfg)
    new, _ = jax.jit(prog._learn)(state, jax.random.PRNGKey(7))
    tau = cfg.agent.tau
    assert int(new.agent.steps) - int(state.agent.steps) == 3
    online = new.agent.params.replace(decoder=None)
    expected = jax.tree.map(lambda t, o: tau * o + (1 - tau) * t, state.agent.target_params, online)
    _leaves_close(new.agent.target_params, expected)
    # The old reading (after every gradient step) moves them three times: a different target.
    prog_old = train.make_program(C.replace(cfg, agent={"target_update": "per_gradient_step"}))
    new_old, _ = jax.jit(prog_old._learn)(state, jax.random.PRNGKey(7))
    assert int(new_old.agent.steps) - int(state.agent.steps) == 3
    online_old = new_old.agent.params.replace(decoder=None)
    once = jax.tree.map(lambda t, o: tau * o + (1 - tau) * t, state.agent.target_params, online_old)
    diffs = [
        float(jnp.max(jnp.abs(x - y)))
        for x, y in zip(
            jax.tree.leaves(once), jax.tree.leaves(new_old.agent.target_params), strict=True
        )
    ]
    assert max(diffs) > 1e-7


@pytest.mark.xdist_group("ci_pixels")
@pytest.mark.parametrize("chunk", [512, 16])
def test_a_phases_targets_and_latents_at_once_are_each_steps_own(chunk, monkeypatch):
    """phase_inputs 'batched' (a GPU's 'auto'): on a minibatch a step of its own, every step's y
    at the phase's targets and every model step's latents at the encoder the actor-critic steps
    left, computed before the steps in batches of PHASE_CHUNK_IMAGES rows (512: all steps at
    once; 16: two of ci's 8-row minibatches at a time, and lax.map's remainder of the model's
    three), must give the phase each step computes for itself ('in_steps', the CPU's 'auto')."""
    cfg = _cfg(obs="pixels", episodes=1)  # test_each_algo's program, compiled once for the group
    a = cfg.agent
    assert not a.reuse_minibatch and a.target_update == "per_phase"
    assert train.phase_inputs_setting(a, "cpu") == "in_steps"
    assert train.phase_inputs_setting(a, "gpu") == "batched"
    prog, state = _state_after_one_episode(cfg)
    monkeypatch.setattr(train, "PHASE_CHUNK_IMAGES", chunk)
    key = jax.random.PRNGKey(5)
    each, losses = jax.jit(prog._learn)(state, key)
    batched = train.make_program(C.replace(cfg, agent={"phase_inputs": "batched"}))
    at_once, losses_at_once = jax.jit(batched._learn)(state, key)
    _leaves_close(at_once.agent, each.agent, rtol=1e-5, atol=1e-6)
    _leaves_close(at_once.model, each.model, rtol=1e-5, atol=1e-6)
    _leaves_close(losses_at_once, losses, rtol=1e-5, atol=1e-6)
    # The phase moved what it should: the encoder (so the model's latents read the moved one).
    moved = [
        float(jnp.max(jnp.abs(x - y)))
        for x, y in zip(
            jax.tree.leaves(each.agent.params.encoder),
            jax.tree.leaves(state.agent.params.encoder),
            strict=True,
        )
    ]
    assert max(moved) > 1e-6 and float(losses["model_loss"]) > 0


def _model_steps_by_hand(prog, m, params, batch):
    """The phase's model steps on one minibatch, each encoding it with `params` (the encoder
    the actor-critic steps left)."""
    update_model = model.make_model_update(prog.latent_model, prog.cfg.cmc)
    for _ in range(prog.cfg.cmc.model_updates_per_step):
        phi, phi_next = (
            prog.agent.encode(params, batch.obs),
            prog.agent.encode(params, batch.next_obs),
        )
        m, _ = update_model(m, phi, prog.action_scale * batch.action, phi_next, batch.reward_ext)
    return m


@pytest.mark.parametrize("targets", ["per_phase", "per_gradient_step"])
def test_authors_phase_is_critic_steps_then_actor_steps_on_one_minibatch_then_targets(targets):
    """The authors' phase by hand: ONE minibatch; U critic steps, A actor steps, model steps on
    it; one target update. Each step by hand computes everything it reads, so the trainer's
    once-a-phase y and latents must equal them; with targets moving at every critic step, y
    does change between the steps (computed once, it would be wrong)."""
    cfg = C.replace(C.tiny(C.authors()), env={"obs": "state"}, agent={"target_update": targets})
    a = cfg.agent
    prog, state = _state_after_one_episode(cfg)
    key = jax.random.PRNGKey(3)
    new, losses = jax.jit(prog._learn)(state, key)

    _, _, _, k_one = jax.random.split(key, 4)
    batch = replay.sample(state.replay, k_one, a.batch_size)
    agent = prog.agent
    s = state.agent
    for _ in range(a.updates_per_step):
        s, m_c = agent.update_critic(s, batch, key)
    for _ in range(a.actor_updates):
        s, m_a = agent.update_actor(s, batch, key)
    if targets == "per_phase":
        s = agent.update_targets(s, a.tau)
    _leaves_close(new.agent, s, rtol=1e-5, atol=1e-6)
    assert int(new.agent.steps) == int(state.agent.steps) + a.updates_per_step
    # The model's steps: latents of the same minibatch from the encoder the critic steps left.
    _leaves_close(new.model, _model_steps_by_hand(prog, state.model, s.params, batch), 1e-5, 1e-6)
    assert float(losses["actor_loss"]) > 0 and float(losses["model_loss"]) > 0
    if targets == "per_phase":  # bench phaseparts' "before" rows time the same phase
        before = jax.jit(bench._phase_latents_each_step(prog))(state, key)
        _leaves_close((new.agent, new.model), before, rtol=1e-5, atol=1e-6)


def test_a_phase_of_joint_steps_on_one_minibatch_is_those_steps_by_hand():
    """The paper's joint actor-critic steps on ONE minibatch (reuse_minibatch without
    actor-only steps): y and the model's latents computed once for all of them must give the
    steps' own results."""
    cfg = C.replace(C.ci(), env={"obs": "state"}, agent={"reuse_minibatch": True})
    a = cfg.agent
    assert a.actor_updates is None and a.target_update == "per_phase"
    prog, state = _state_after_one_episode(cfg)
    key = jax.random.PRNGKey(4)
    new, _ = jax.jit(prog._learn)(state, key)
    batch = replay.sample(state.replay, jax.random.split(key, 4)[3], a.batch_size)
    agent, s = prog.agent, state.agent
    for _ in range(a.updates_per_step):
        s, _ = agent.update(s, batch, key)
    s = agent.update_targets(s, a.tau)
    _leaves_close(new.agent, s, rtol=1e-5, atol=1e-6)
    _leaves_close(new.model, _model_steps_by_hand(prog, state.model, s.params, batch), 1e-5, 1e-6)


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
    ("authors", "grasp", "pixels"),
    ("paper", "grasp", "state"),
]
"""Reach from state vectors is no case here: paper's is ci's own (ci = tiny(paper()); state
ignores the decoder), which most tests of the suite run, and the authors' is the runner's
program in test_sensitivity and the phase tests' above. Nor is authors grasp state: each of its
pairs is a case (authors + grasp here in pixels, grasp + state in paper's, authors + state in
test_sensitivity), and its grasp compile was ~24 s of the suite's 2-core budget."""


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
        for k, v in r.items():
            assert np.isfinite(float(v)), (k, r)
        assert abs(float(r["r_int"])) <= 1.0
    assert float(rows[-1]["critic_loss"]) > 0 and float(rows[-1]["model_loss"]) > 0
    with open(f"{out}/config.json") as f:
        assert runner.config_from_dict(json.load(f)) == cfg
