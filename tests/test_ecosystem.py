"""Our tasks in Brax / Playground / Gymnasium code, and Playground's tasks in our trainer. Needs
the ecosystem extra; each test skips without the package it is about.

Step counts are tiny: every MJX step compiles for seconds on the 2-core CPU, so the tests keep
to one or two compiled programs each, and Brax's trainers (run with `compat.install_brax_shims()`)
to their three: reset, the training epoch and the evaluation.
"""

import csv
import functools
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from cmc_jax import compat, envs, tasks  # noqa: E402
from cmc_jax import config as C  # noqa: E402

CARTPOLE = "playground:CartpoleBalance"
# Longer than any Brax episode below: Brax's EpisodeWrapper reads an env's own done as a
# termination, so an env must not hit its own time limit first (see README).
LONG = 1000


def _rows(out):
    with open(os.path.join(out, "metrics.csv"), newline="") as f:
        return list(csv.DictReader(f))


def _assert_finite_rows(rows, n):
    assert len(rows) == n
    for r in rows:
        for k, v in r.items():
            assert np.isfinite(float(v)), (k, r)


def _random_policy(batch, action_size):
    def policy(obs, key):
        del obs
        return jax.random.uniform(key, (batch, action_size), minval=-1.0, maxval=1.0), {}

    return policy


# -- the contract that Brax's wrappers rely on ----------------------------------------------------
@pytest.mark.parametrize("name", tasks.names())
def test_step_keeps_the_metric_and_info_keys_it_was_given(name):
    """Brax's EvalWrapper adds metrics["reward"] and carries the state through lax.scan, whose
    carry must keep one structure: step may add keys, never drop them. Traced only, no compile."""
    env = envs.make(name, pixels=False)
    s = jax.eval_shape(env.reset, jax.random.PRNGKey(0))
    s = s.replace(metrics={**s.metrics, "reward": s.reward}, info={**s.info, "extra": s.reward})
    nxt = jax.eval_shape(env.step, s, jax.ShapeDtypeStruct((env.action_size,), jnp.float32))
    assert set(s.metrics) <= set(nxt.metrics), set(s.metrics) - set(nxt.metrics)
    assert set(s.info) <= set(nxt.info), set(s.info) - set(nxt.info)


# -- our tasks in Brax's / Playground's code ------------------------------------------------------
T_BRAX, B_BRAX = 3, 2


def test_brax_generate_unroll_runs_reach_with_pixels_through_playground_wrapper():
    """The obs dict a vision trainer sees, Brax's truncation and Playground's auto-reset."""
    pytest.importorskip("brax")
    wrapper = pytest.importorskip("mujoco_playground").wrapper
    from brax.training import acting

    T, B = T_BRAX, B_BRAX
    env = envs.make("reach", episode_length=LONG)
    wrapped = wrapper.wrap_for_brax_training(env, episode_length=T)
    state = jax.jit(wrapped.reset)(jax.random.split(jax.random.PRNGKey(0), B))
    _, data = acting.generate_unroll(
        wrapped,
        state,
        _random_policy(B, env.action_size),
        jax.random.PRNGKey(1),
        unroll_length=T + 1,
        extra_fields=("truncation",),
    )
    h, w, _ = env.observation_size["pixels/view_0"]
    assert data.observation["pixels/view_0"].shape == (T + 1, B, h, w, 3)
    assert data.observation["pixels/view_0"].dtype == jnp.uint8
    assert data.observation["state"].shape == (T + 1, B, *env.observation_size["state"])
    assert np.isfinite(np.asarray(data.reward)).all()
    trunc = np.asarray(data.extras["state_extras"]["truncation"])
    # Brax's time limit ends step T as a truncation (not a termination) for every world.
    np.testing.assert_array_equal(trunc[T - 1], np.ones(B))
    # The step after it runs in the auto-reset episode: its own first step.
    np.testing.assert_array_equal(trunc[T], np.zeros(B))
    # Auto-reset restored the first observation (the cached first state, Brax's semantics).
    np.testing.assert_array_equal(data.next_observation["state"][T - 1], state.obs["state"])


@pytest.mark.parametrize("name", tasks.names())
def test_brax_evaluator_runs_our_env_through_playground_wrapper(name):
    """Every env, state observations (the Evaluator's unroll is generate_unroll too)."""
    pytest.importorskip("brax")
    wrapper = pytest.importorskip("mujoco_playground").wrapper
    from brax.training import acting

    T, B = T_BRAX, B_BRAX
    env = envs.make(name, pixels=False, episode_length=LONG)
    evaluator = acting.Evaluator(
        wrapper.wrap_for_brax_training(env, episode_length=T),
        lambda params: _random_policy(B, env.action_size),
        num_eval_envs=B,
        episode_length=T,
        action_repeat=1,
        key=jax.random.PRNGKey(2),
    )
    metrics = evaluator.run_evaluation(None, {})
    assert metrics["eval/avg_episode_length"] == T
    for k in ("eval/episode_reward", "eval/episode_success", "eval/episode_distance"):
        assert np.isfinite(metrics[k]), k


T_TRAIN = 10  # Brax's episode length in the trainer runs


def _brax_trainer_metrics(train_fn, env, num_timesteps, **kw):
    """Run a Brax trainer with our shim installed; its one progress report and its params."""
    wrapper = pytest.importorskip("mujoco_playground").wrapper
    compat.install_brax_shims()  # Brax 0.14.2 calls jax.device_put_replicated (see compat)
    reports = []
    _, params, _ = train_fn(
        env,
        num_timesteps=num_timesteps,
        episode_length=T_TRAIN,
        wrap_env_fn=wrapper.wrap_for_brax_training,
        num_envs=4,
        num_eval_envs=2,
        num_evals=1,
        seed=0,
        progress_fn=lambda step, metrics: reports.append((step, dict(metrics))),
        **kw,
    )
    assert [step for step, _ in reports] == [num_timesteps]  # one report, after all the env steps
    metrics = reports[0][1]
    if kw.get("run_evals", True):  # the report holds the evaluator's episodes of our env
        assert 0 < metrics["eval/avg_episode_length"] <= T_TRAIN
        for k in ("eval/episode_reward", "eval/episode_success", "eval/episode_distance"):
            assert np.isfinite(metrics[k]), (k, metrics)
    for leaf in jax.tree.leaves(params):
        assert np.isfinite(np.asarray(leaf)).all()
    return metrics, params


def test_brax_ppo_trains_on_reach_state():
    """Brax's own PPO on our state reach: 5 updates of 40 env steps, 8-unit networks. No eval
    episodes (their unroll is one more compile of our env, ~7 s of the suite): SAC's run and
    test_brax_evaluator_runs_our_env_through_playground_wrapper evaluate."""
    pytest.importorskip("brax")
    from brax.training.agents.ppo import networks as ppo_networks
    from brax.training.agents.ppo import train as ppo

    env = envs.make("reach", pixels=False, episode_length=LONG)
    metrics, (_, policy, value) = _brax_trainer_metrics(
        ppo.train,
        env,
        num_timesteps=200,  # batch_size * unroll_length * num_minibatches = 40 per update
        unroll_length=5,
        batch_size=4,
        num_minibatches=2,
        num_updates_per_batch=1,
        use_pmap_on_reset=False,
        run_evals=False,
        network_factory=functools.partial(
            ppo_networks.make_ppo_networks,
            policy_hidden_layer_sizes=(8,),
            value_hidden_layer_sizes=(8,),
        ),
    )
    assert np.isfinite(metrics["training/policy_loss"])
    # The obs dict's "state" entry in, a Gaussian's loc and scale per action out.
    assert policy["params"]["hidden_0"]["kernel"].shape == (*env.observation_size["state"], 8)
    assert policy["params"]["hidden_1"]["kernel"].shape == (8, 2 * env.action_size)
    assert value["params"]["hidden_1"]["kernel"].shape == (8, 1)


def test_brax_sac_trains_on_reach_state():
    """Brax's own SAC on our state reach: 16 env steps of prefill, then 12 actor steps on 4
    worlds with one update each, 8-unit networks."""
    pytest.importorskip("brax")
    wrapper = pytest.importorskip("mujoco_playground").wrapper
    from brax.training.agents.sac import networks as sac_networks
    from brax.training.agents.sac import train as sac

    class StateObs(wrapper.Wrapper):
        """Brax's SAC takes an array observation, not a dict: our state vector."""

        def reset(self, rng):
            s = self.env.reset(rng)
            return s.replace(obs=s.obs["state"])

        def step(self, state, action):
            s = self.env.step(state, action)
            return s.replace(obs=s.obs["state"])

        @property
        def observation_size(self):
            return self.env.observation_size["state"][0]

    env = StateObs(envs.make("reach", pixels=False, episode_length=LONG))
    metrics, (_, policy) = _brax_trainer_metrics(
        sac.train,
        env,
        num_timesteps=64,
        batch_size=8,
        min_replay_size=16,
        max_replay_size=64,
        network_factory=functools.partial(sac_networks.make_sac_networks, hidden_layer_sizes=(8,)),
    )
    assert np.isfinite(metrics["training/critic_loss"])
    assert np.isfinite(metrics["training/actor_loss"])
    assert policy["params"]["hidden_1"]["kernel"].shape == (8, 2 * env.action_size)


# -- Playground's tasks in our trainer ------------------------------------------------------------
def test_playground_env_follows_our_contract():
    pytest.importorskip("mujoco_playground")
    T = 3
    env = envs.make(CARTPOLE, episode_length=T)
    assert env.observation_size == {"state": (5,)}
    assert env.action_size == 1 and env.episode_length == T

    @jax.jit
    def rollout(key):
        s0 = env.reset(key)

        def step(s, _):
            s = env.step(s, jnp.zeros((env.action_size,)))
            return s, (s.reward, s.done, s.info["truncation"], s.metrics["success"])

        return s0, jax.lax.scan(step, s0, None, length=T)[1]

    s0, (reward, done, trunc, success) = rollout(jax.random.PRNGKey(0))
    assert s0.obs["state"].dtype == jnp.float32
    assert float(s0.metrics["success"]) == 0.0 and float(s0.metrics["distance"]) == 0.0
    assert any(k.startswith("reward/") for k in s0.metrics)  # Playground's reward terms kept
    assert (np.asarray(reward) > 0).all()  # upright pole: Playground's own reward
    np.testing.assert_array_equal(done, [0, 0, 1])
    np.testing.assert_array_equal(trunc, [0, 0, 1])
    np.testing.assert_array_equal(success, [0, 0, 0])


def test_playground_names_and_arguments_are_checked():
    pytest.importorskip("mujoco_playground")
    with pytest.raises(ValueError, match="state observations only"):
        envs.make(CARTPOLE, pixels=True)
    with pytest.raises(ValueError, match="unknown reward"):
        envs.make(CARTPOLE, reward="shaped")
    with pytest.raises(C.ConfigError, match="unknown MuJoCo Playground env 'NoSuchEnv'"):
        envs.make("playground:NoSuchEnv")
    assert envs.declared(CARTPOLE) == (
        "reward",
        "pixels",
        "episode_length",
        "max_step_deg",
        "render_quality",
        "config_overrides",
    )
    with pytest.raises(TypeError, match=f"task '{CARTPOLE}' takes no override 'substeps'"):
        envs.make(CARTPOLE, substeps=2)
    with pytest.raises(C.ConfigError, match="state observations only"):
        C.EnvConfig(task=CARTPOLE)  # obs defaults to pixels
    with pytest.raises(C.ConfigError, match="unknown task 'playground:'"):
        C.EnvConfig(task="playground:", obs="state")
    assert C.EnvConfig(task=CARTPOLE, obs="state").task == CARTPOLE


def test_cli_trains_on_a_playground_task(tmp_path):
    """The command line (so the runner) on a Playground task: CACLA without CMC, 3 episodes of
    2 seeds (one run: the actor rule and CMC are task-independent, and a second run of the
    trainer on the same task was ~17 s of the suite)."""
    pytest.importorskip("mujoco_playground")
    from experiments import run

    out = str(tmp_path / "cacla")
    run.main(
        f"--task {CARTPOLE} --obs state --algo cacla --preset ci --episodes 3 --seeds 2 "
        f"--out {out} --no-progress".split()
    )
    rows = _rows(out)
    _assert_finite_rows(rows, 3 * 2)
    assert float(rows[-1]["critic_loss"]) > 0.0  # learning started (warm-up is 8 steps)
    assert all(float(r["planner_fraction"]) == 0.0 for r in rows)


# -- one world as a gymnasium.Env -----------------------------------------------------------------
# grasp on MuJoCo Warp too: one world whose Warp buffers the adapter's jitted reset and step share;
# and on MuJoCo's C physics, whose host callback the adapter's jitted step calls.
GYM_CASES = (
    [("reach", {"render_mode": "rgb_array"})]
    + [(name, {"pixels": False}) for name in tasks.names()]
    + [("grasp", {"pixels": False, "impl": "warp"}), ("grasp", {"pixels": False, "impl": "mujoco"})]
)


@pytest.mark.parametrize(("name", "kw"), GYM_CASES, ids=[f"{n}-{k}" for n, k in GYM_CASES])
def test_gym_adapter_passes_gymnasium_env_checker(name, kw):
    pytest.importorskip("gymnasium")
    if kw.get("impl") == "warp":
        pytest.importorskip("warp", reason="impl='warp' needs warp-lang (the ecosystem extra)")
    from gymnasium.utils.env_checker import check_env

    from cmc_jax.envs import gym_adapter

    env = gym_adapter.make(name, **kw)
    ours = env.env
    if kw.get("pixels", True):
        h, w, _ = ours.observation_size["pixels/view_0"]
        assert env.observation_space.shape == (h, w, 3)
        assert env.observation_space.dtype == np.uint8
    else:
        assert env.observation_space.shape == ours.observation_size["state"]
        assert env.observation_space.dtype == np.float32
    assert env.action_space.shape == (ours.action_size,)
    check_env(env)
    obs, _ = env.reset(seed=7)
    np.testing.assert_array_equal(obs, env.reset(seed=7)[0])
    env.step(env.action_space.sample())
    # Every step ran the one compiled program (check_env steps with many sampled actions).
    assert env._step._cache_size() == 1
    if env.render_mode == "rgb_array":
        frame = env.render()
        assert frame.dtype == np.uint8 and frame.shape[-1] == 3 and frame.max() > 0


def test_gym_adapter_renders_a_state_env_from_a_pixel_twin():
    """A state env asked for rgb_array renders (built with pixels) but still observes the state.
    Construction only: the compiled path is the pixel case above."""
    pytest.importorskip("gymnasium")
    from cmc_jax.envs import gym_adapter

    env = gym_adapter.make("reach", pixels=False, render_mode="rgb_array")
    assert env.obs_key == "state" and "pixels/view_0" in env.env.observation_size
    assert env.observation_space.shape == env.env.observation_size["state"]
    with pytest.raises(ValueError, match="needs an env that renders"):
        gym_adapter.GymEnv(envs.make("reach", pixels=False), render_mode="rgb_array")
