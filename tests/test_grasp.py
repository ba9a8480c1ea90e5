"""The grasp task (Sec. V-B): pixels, solvability by a scripted grasp, topple, rewards, purity.

MJX compiles slowly on CPU, so every test shares two compiled programs: jit(vmap(step)) of a dense
env with pixels at batch B, and of a sparse env without pixels at batch B_SPARSE.
"""

import math
import os
from types import SimpleNamespace

os.environ.setdefault("MUJOCO_GL", "egl")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from cmc_jax import envs  # noqa: E402
from cmc_jax.envs import grasp  # noqa: E402

# The tests of the two shared programs run on one xdist worker, which compiles each once (spread
# over both workers, each compiled them: ~25 s more of the 2-core suite).
SHARED = pytest.mark.xdist_group("grasp_jax")
B = 32
B_SPARSE = 8
MAX_STEP = math.radians(20.0)
START = math.radians(grasp.START_DEG)


def _compiled(env: grasp.GraspEnv) -> SimpleNamespace:
    traces = []

    def step(state, action):
        traces.append(None)  # runs once per trace, never per call
        return env.step(state, action)

    return SimpleNamespace(
        env=env, reset=jax.jit(jax.vmap(env.reset)), step=jax.jit(jax.vmap(step)), traces=traces
    )


@pytest.fixture(scope="module")
def dense():
    return _compiled(grasp.GraspEnv(reward="dense", pixels=True))


@pytest.fixture(scope="module")
def sparse():
    return _compiled(grasp.GraspEnv(reward="sparse", pixels=False))


def _keys(n, seed=0):
    return jax.random.split(jax.random.PRNGKey(seed), n)


def rollout(c, state, policy, steps):
    """Steps every world; returns each world's fields at its first done (or at the last step)."""
    first = None
    ended = np.zeros(state.done.shape, bool)
    for _ in range(steps):
        state = c.step(state, policy(state))
        fields = {
            "reward": np.asarray(state.reward),
            "done": np.asarray(state.done),
            "truncation": np.asarray(state.info["truncation"]),
            **{k: np.asarray(v) for k, v in state.metrics.items()},
            "fingers": np.degrees(np.asarray(state.obs["state"][:, 3:6])),  # index1, index2, thumb
        }
        if first is None:
            first = fields
        else:
            for k, v in fields.items():
                first[k] = np.where(ended.reshape(-1, *[1] * (v.ndim - 1)), first[k], v)
        ended |= fields["done"] > 0
    return first, state


def _with(state, qpos=None, ctrl=None, userdata=None):
    data = state.data
    data = data.replace(
        qpos=data.qpos if qpos is None else qpos,
        ctrl=data.ctrl if ctrl is None else ctrl,
        userdata=data.userdata if userdata is None else userdata,
    )
    return state.replace(data=data)


def _hand_center_mujoco(env, shoulder):
    """c^h from MuJoCo's own kinematics (independent of the env's closed form)."""
    m = env.mj_model
    d = mujoco.MjData(m)
    d.qpos[m.joint("r_shoulder").qposadr[0]] = shoulder
    mujoco.mj_kinematics(m, d)
    return np.array(d.site("hand_center").xpos)


# -- contract ----------------------------------------------------------------------------------


def test_registry_and_sizes():
    env = envs.make("grasp", pixels=False, episode_length=7)
    assert isinstance(env, grasp.GraspEnv)
    assert env.action_size == 2 and env.episode_length == 7
    assert env.observation_size == {"state": (grasp.STATE_SIZE,)}
    with pytest.raises(ValueError):
        grasp.GraspEnv(reward="shaped", pixels=False)


@SHARED
def test_pixels_under_jit_vmap(dense):
    state = dense.reset(_keys(B))
    assert dense.env.observation_size == {"pixels/view_0": (32, 64, 3), "state": (13,)}
    state = dense.step(state, jnp.tile(jnp.array([0.5, -1.0]), (B, 1)))
    px = np.asarray(state.obs["pixels/view_0"])
    assert px.shape == (B, 32, 64, 3) and px.dtype == np.uint8
    assert state.obs["state"].shape == (B, 13) and state.obs["state"].dtype == jnp.float32
    # The red glass is in every frame (camera placement and colours).
    red = (px[..., 0] > 150) & (px[..., 1] < 60) & (px[..., 2] < 60)
    assert red.sum(axis=(1, 2)).min() >= 4
    # action[0] = 0.5 moved the shoulder target by half the 20-degree max step.
    np.testing.assert_allclose(state.obs["state"][:, 1], START + MAX_STEP / 2, atol=1e-6)
    assert float(jnp.abs(state.obs["state"][:, 0] - state.obs["state"][:, 1]).max()) < 0.02


# -- solvability and failure -------------------------------------------------------------------


@SHARED
def test_scripted_grasp_succeeds(dense):
    state = dense.reset(_keys(B, seed=1))
    out, _ = rollout(dense, state, lambda s: dense.env.scripted_action(s.obs["state"]), steps=8)
    success = out["success"] > 0
    assert success.mean() >= 0.7, f"scripted grasp succeeded in {success.mean():.0%} of resets"
    np.testing.assert_array_equal(out["reward"][success], 1.0)
    np.testing.assert_array_equal(out["done"][success], 1.0)
    np.testing.assert_array_equal(out["truncation"][success], 0.0)
    np.testing.assert_array_equal(out["grasped"][success], 1.0)
    assert (out["distance"][success] < grasp.SUCCESS_DISTANCE).all()


@SHARED
def test_sweep_through_glass_topples_it(sparse):
    state = sparse.reset(_keys(B_SPARSE, seed=2))
    assert set(state.obs) == {"state"}
    for close in (-1.0, 1.0):  # open hand (palm pushes) and closed hand (checks, then knocks)
        sweep = jnp.tile(jnp.array([1.0, close]), (B_SPARSE, 1))
        out, _ = rollout(sparse, state, lambda s, a=sweep: a, steps=8)
        np.testing.assert_array_equal(out["toppled"], 1.0)
        np.testing.assert_array_equal(out["reward"], -1.0)
        np.testing.assert_array_equal(out["reward/dense"], -1.0)
        np.testing.assert_array_equal(out["done"], 1.0)
        np.testing.assert_array_equal(out["truncation"], 0.0)
        np.testing.assert_array_equal(out["success"], 0.0)


# -- rewards on constructed states -------------------------------------------------------------


def _constructed(c, n):
    """n worlds in four groups: glass on its side, glass off the table, glass far away (open
    hand), glass far away with a close command and the step limit reached."""
    env, m = c.env, c.env.mj_model
    state = c.reset(_keys(n, seed=3))
    g = m.joint("glass").qposadr[0]
    qpos = np.array(state.data.qpos)
    far = np.array([0.45, 0.25, m.geom("table_top").pos[2] + m.geom("glass").size[1]])
    side = math.sqrt(0.5)
    group = np.arange(n) % 4
    qpos[group == 0, g : g + 7] = [0.3, -0.1, 0.48, side, side, 0.0, 0.0]  # lying on the table
    qpos[group == 1, g : g + 7] = [0.65, 0.25, far[2], 1.0, 0.0, 0.0, 0.0]  # beside the table
    qpos[group >= 2, g : g + 7] = [*far, 1.0, 0.0, 0.0, 0.0]
    userdata = np.array(state.data.userdata)
    userdata[group == 3, 0] = env.episode_length - 1
    action = np.tile([0.0, -1.0], (n, 1))
    action[group == 3, 1] = 1.0
    state = _with(state, qpos=jnp.asarray(qpos), userdata=jnp.asarray(userdata))
    return c.step(state, jnp.asarray(action)), group, far


@SHARED
def test_dense_reward_cases(dense):
    state, group, far = _constructed(dense, B)
    r, done, trunc = (np.asarray(x) for x in (state.reward, state.done, state.info["truncation"]))
    expected = np.linalg.norm(far - _hand_center_mujoco(dense.env, START))
    np.testing.assert_array_equal(r[group < 2], -1.0)
    np.testing.assert_array_equal(done[group < 2], 1.0)
    np.testing.assert_array_equal(trunc[group < 2], 0.0)
    distance = np.asarray(state.metrics["distance"])
    np.testing.assert_allclose(distance[group == 2], expected, atol=1e-4)
    # After a failed check the shoulder is back within a fraction of a degree: c^h within 5 mm.
    np.testing.assert_allclose(distance[group == 3], expected, atol=5e-3)
    np.testing.assert_array_equal(r[group >= 2], -distance[group >= 2])
    np.testing.assert_array_equal(done[group == 2], 0.0)
    np.testing.assert_array_equal(done[group == 3], 1.0)
    np.testing.assert_array_equal(trunc[group == 3], 1.0)
    np.testing.assert_array_equal(np.asarray(state.metrics["reward/sparse"])[group >= 2], 0.0)
    # The failed check (group 3) reopened the hand and brought the shoulder back to its target.
    obs = np.asarray(state.obs["state"])
    np.testing.assert_array_equal(obs[group == 3, 2], 0.0)
    np.testing.assert_allclose(obs[group == 3, 0], START, atol=math.radians(1.0))
    np.testing.assert_array_equal(np.asarray(state.metrics["success"]), 0.0)


@SHARED
@pytest.mark.parametrize("physics", ["sparse", "host"])  # MJX's JAX physics, MuJoCo's C
def test_sparse_reward_cases(physics, request):
    state, group, _ = _constructed(request.getfixturevalue(physics), B_SPARSE)
    r = np.asarray(state.reward)
    np.testing.assert_array_equal(r[group < 2], -1.0)
    np.testing.assert_array_equal(r[group >= 2], 0.0)
    assert (np.asarray(state.metrics["reward/dense"])[group >= 2] < -0.1).all()


@SHARED
def test_shoulder_target_is_clipped_to_range(sparse):
    state = sparse.reset(_keys(B_SPARSE, seed=4))
    near_limit = math.radians(95.0)
    ctrl = state.data.ctrl.at[:, 0].set(near_limit)
    shoulder = sparse.env.mj_model.joint("r_shoulder").qposadr[0]
    qpos = state.data.qpos.at[:, shoulder].set(near_limit)
    state = sparse.step(
        _with(state, qpos=qpos, ctrl=ctrl), jnp.tile(jnp.array([1.0, -1.0]), (B_SPARSE, 1))
    )
    np.testing.assert_allclose(state.obs["state"][:, 1], math.radians(100.0), atol=1e-6)


# -- purity ------------------------------------------------------------------------------------


@SHARED
def test_determinism(dense):
    a, b = dense.reset(_keys(B, seed=5)), dense.reset(_keys(B, seed=5))
    jax.tree.map(np.testing.assert_array_equal, a, b)
    other = dense.reset(_keys(B, seed=6))
    assert not np.allclose(a.obs["state"][:, 9:12], other.obs["state"][:, 9:12])
    action = jnp.tile(jnp.array([1.0, 1.0]), (B, 1))
    s1, s2 = dense.step(a, action), dense.step(b, action)
    jax.tree.map(np.testing.assert_array_equal, s1.obs, s2.obs)
    np.testing.assert_array_equal(s1.data.qpos, s2.data.qpos)
    np.testing.assert_array_equal(s1.reward, s2.reward)


@SHARED
def test_no_retracing(dense):
    state = dense.reset(_keys(B, seed=7))
    action = jnp.zeros((B, 2))
    after = dense.step(state, action)
    dense.step(after, action)
    avals = lambda s: jax.tree.map(lambda x: (x.shape, x.dtype, jax.typeof(x).weak_type), s)
    assert avals(state) == avals(after)
    assert len(dense.traces) == 1


# -- MuJoCo's C library on the host (impl="mujoco": one pure_callback a step) -----------------


@pytest.fixture(scope="module")
def host():
    return _compiled(grasp.GraspEnv(reward="sparse", pixels=False, impl="mujoco"))


def test_mujoco_physics_solves_the_scripted_grasp_and_a_sweep_topples(host):
    """The scripted-grasp table's criterion (32 of 32 random resets) holds on MuJoCo's C physics,
    and a sweep through the glass topples it with the hand open or closed."""
    state = host.reset(_keys(B, seed=1))
    out, _ = rollout(host, state, lambda s: host.env.scripted_action(s.obs["state"]), steps=8)
    np.testing.assert_array_equal(out["success"], 1.0)
    np.testing.assert_array_equal(out["toppled"], 0.0)
    np.testing.assert_array_equal(out["grasped"], 1.0)
    # a success keeps the state after its check (the release it also ran is dropped): the
    # fingers still closed on the glass (9-16 deg here; open is -30)
    assert out["fingers"].min() > 5.0
    state = host.reset(_keys(B_SPARSE, seed=2))
    for close in (-1.0, 1.0):
        sweep = jnp.tile(jnp.array([1.0, close]), (B_SPARSE, 1))
        out, _ = rollout(host, state, lambda s, a=sweep: a, steps=8)
        np.testing.assert_array_equal(out["toppled"], 1.0)
        np.testing.assert_array_equal(out["success"], 0.0)


def test_mujoco_physics_steps_a_batch_as_each_world_alone_on_any_thread_count(
    host, tmp_path, monkeypatch
):
    """vmap hands the host the whole batch in one call; each world's outputs are those of the
    world's inputs handed over alone (unbatched), bit for bit, and a program whose host steps
    the worlds on 2 threads gives the same rows as on 1."""
    n = 4
    actions = jax.random.uniform(jax.random.PRNGKey(4), (3, n, 2), minval=-1.0, maxval=1.0)
    actions = actions.at[:, :, 1].set(jnp.array([1.0, -1.0, 1.0, 1.0]))  # closes: check, release
    threads = grasp.GraspEnv(reward="sparse", pixels=False, impl="mujoco", physics_threads=2)
    batched = other = host.reset(_keys(n, seed=8))
    two = jax.jit(jax.vmap(threads.step))
    for a in actions:
        batched, other = host.step(batched, a), two(other, a)
    jax.tree.map(np.testing.assert_array_equal, other, batched)
    assert float(jnp.abs(batched.data.qvel).max()) > 0
    # the callback packs its fields into one array each way, and splits what jax hands it (a
    # jax Array) as numpy's: split as a jax Array, each field would be a jax op a step
    split, seen = grasp._split, []
    monkeypatch.setattr(grasp, "_split", lambda x, *a: seen.append(type(x)) or split(x, *a))
    d = batched.data
    sent = np.concatenate(
        [d.qpos, d.qvel, np.stack([d.time, d.qpos[:, 0], d.qpos[:, 0] - 0.3, np.ones(n)], -1)], -1
    ).astype(np.float32)
    packed = host.env._host._call(jnp.asarray(sent))
    assert seen == [np.ndarray] and packed.shape == (n, sum(host.env._host._out))
    unpacked = host.env._host._run(*(np.asarray(x) for x in (d.qpos, d.qvel, d.time)),
                                   sent[:, -3], sent[:, -2], np.ones(n, bool))  # fmt: skip
    for got, want in zip(split(packed, host.env._host._out), unpacked, strict=True):
        np.testing.assert_array_equal(got.reshape(want.shape), want)
    # the host's call: a batch against its worlds one at a time
    d = batched.data
    rng = np.random.default_rng(0)
    target = rng.uniform(-1.0, 0.5, n).astype(np.float32)
    inputs = (d.qpos, d.qvel, d.time, target, target - 0.3, np.arange(n) != 1)
    inputs = [np.asarray(x) for x in inputs]
    whole = host.env._host._run(*inputs)
    for i in range(n):
        for got, want in zip(host.env._host._run(*(x[i] for x in inputs)), whole, strict=True):
            assert got.shape == want.shape[1:]
            np.testing.assert_array_equal(got, want[i])
    assert whole[-1].dtype == bool and whole[0].dtype == np.float32
    # A world MuJoCo finds unstable (it would reset it to qpos0) holds NaNs, as MJX's would, and
    # keeps them; the others are untouched by it. Its clock reads 0, as at an episode's start,
    # where a reset to time 0 at the first substep leaves the time a step on, as expected.
    monkeypatch.chdir(tmp_path)  # MuJoCo logs its warning to MUJOCO_LOG.TXT in the cwd
    blown = [x.copy() for x in inputs]
    blown[1][2], blown[2][2] = 1e30, 0.0
    first = host.env._host._run(*blown)
    again = host.env._host._run(*first[:3], *blown[3:])
    short = grasp.GraspEnv(pixels=False, impl="mujoco", substeps=1)._host._run(*blown)
    for out in (first, again, short):
        assert np.isnan(out[0][2]).all() and np.isnan(out[1][2]).all()
    for i in (0, 1, 3):
        np.testing.assert_array_equal(first[0][i], whole[0][i])
    assert "unstable" in (tmp_path / "MUJOCO_LOG.TXT").read_text()
    # a world that blows up in its second phase (here a NaN target) keeps its first phase's
    # state: a check that succeeded stands though the release after it failed
    state = np.concatenate([inputs[2][:, None], inputs[0], inputs[1]], axis=1).astype(float)
    ctrl = np.stack([np.asarray(d.ctrl, float)] * 2, axis=1)
    ctrl[1, 1] = np.nan
    ends = host.env._host._rollout(state, ctrl)
    assert np.isfinite(ends[:, 0]).all() and np.isnan(ends[1, 1, 1:]).all()
    assert np.isfinite(np.delete(ends[:, 1], 1, axis=0)).all()
    clock = state[:, None, 0] + [0.1, 0.2]  # each phase 10 steps of 10 ms
    np.testing.assert_allclose(ends[:, 0, 0], clock[:, 0], atol=1e-9)
    np.testing.assert_allclose(np.delete(ends[:, 1, 0], 1), np.delete(clock[:, 1], 1), atol=1e-9)


def test_mujoco_physics_follows_mjx_and_leaves_the_phases_targets(sparse, host):
    """Against MJX's JAX physics from the same resets: moving away from the glass and closing
    (the act phase, the check, which fails, then the release), the hand's joints agree to float
    rounding of another implementation, and ctrl is the last phase's targets exactly (the
    release's: the step's shoulder target, the hand open); the host's measures (numpy) are the
    env's (jax.numpy) on the same qpos."""
    a, b = sparse.reset(_keys(B_SPARSE, seed=9)), host.reset(_keys(B_SPARSE, seed=9))
    jax.tree.map(np.testing.assert_array_equal, a.obs, b.obs)
    away = jnp.tile(jnp.array([-1.0, 1.0]), (B_SPARSE, 1))
    for _ in range(2):
        a, b = sparse.step(a, away), host.step(b, away)
    np.testing.assert_allclose(b.data.qpos[:, :5], a.data.qpos[:, :5], atol=2e-3)
    np.testing.assert_array_equal(b.data.ctrl, a.data.ctrl)
    finger = math.radians(grasp.FINGER_OPEN_DEG)
    np.testing.assert_allclose(b.data.ctrl[:, 1:], finger, rtol=1e-6)
    np.testing.assert_array_equal(b.metrics["success"], 0.0)
    assert float(jnp.abs(b.data.qpos[:, 0] - a.data.qpos[:, 0]).max()) > 0  # not MJX's bits
    env = host.env
    qpos = np.asarray(b.data.qpos)
    for x, y in zip(env._measure(qpos, np), env._measure(jnp.asarray(qpos)), strict=True):
        np.testing.assert_allclose(x, y, rtol=1e-5, atol=1e-6)
    one = env._measure(qpos[0], np)
    np.testing.assert_allclose(one[0], env._measure(qpos, np)[0][0])
    with pytest.raises(ValueError, match="physics_threads"):
        grasp.GraspEnv(pixels=False, impl="mujoco", physics_threads=0)
    # the config reaches the env: impl and threads (make_env's values)
    from cmc_jax import config as C
    from cmc_jax import train

    cfg = C.replace(C.ci(), env={"task": "grasp", "impl": "mujoco", "physics_threads": 3})
    made = train.make_env(cfg, pixels=False)
    assert made._impl == "mujoco" and made._host._threads == 3 and made.worlds is None
    # 'auto' (the default): 1 on a CPU, as here; min(8, the CPUs) on an accelerator
    auto = C.replace(cfg, env={"physics_threads": "auto"})
    assert C.EnvConfig().physics_threads == "auto"
    assert train.make_env(auto, pixels=False)._host._threads == 1
    cpus = os.cpu_count() or 1
    assert grasp.physics_threads_setting("auto", "gpu") == min(8, cpus)
    assert grasp.physics_threads_setting("auto", "cpu") == 1
    assert grasp.physics_threads_setting(3, "gpu") == 3


# -- MuJoCo Warp (impl="warp": its kernels through XLA's FFI, here on the CPU) -----------------

B_WARP = 8


def _warp_or_skip():
    pytest.importorskip("warp", reason="impl='warp' needs warp-lang (the ecosystem extra)")


@pytest.mark.xdist_group("warp")  # one worker compiles Warp's kernels (~40 s cold)
def test_warp_physics_grasps_with_one_contact_buffer_for_all_worlds():
    _warp_or_skip()
    env = grasp.GraspEnv(reward="sparse", pixels=False, impl="warp", worlds=B_WARP)
    c = SimpleNamespace(env=env, step=jax.jit(env.vmap_step))
    state = jax.jit(env.vmap_reset)(_keys(B_WARP, seed=1))
    out, last = rollout(c, state, lambda s: env.scripted_action(s.obs["state"]), steps=8)
    # The scripted grasp solves every reset on Warp as on JAX (the module docstring's table).
    np.testing.assert_array_equal(out["success"], 1.0)
    np.testing.assert_array_equal(out["toppled"], 0.0)
    # The contact buffer stays one for all worlds (a batched copy would be one per world), and
    # holds the worlds' contacts: it is sized by `worlds`.
    contacts = last.data._impl.contact__dist
    assert contacts.shape == (env._data0._impl.naconmax,)
    assert env._data0._impl.naconmax == B_WARP * mjx_warp_per_world()
    assert int(last.data._impl.nacon[0]) > B_WARP  # every world's hand holds its glass
    with pytest.raises(ValueError, match="unknown impl"):
        grasp.GraspEnv(pixels=False, impl="cuda")


@pytest.mark.xdist_group("warp")
def test_warp_phases_unrolled_are_the_scanned_phases_bit_for_bit():
    """warp_phases="unrolled" drops the act phase's select (XLA's copies around the FFI call):
    the same steps give the same data, observations and metrics, through checks and releases."""
    _warp_or_skip()
    keys, outs = _keys(2, seed=4), []
    # Both hands close every step, so the check (and, failing it, the release) phases run.
    actions = jnp.array([[[0.5, 1.0], [-0.3, 1.0]], [[1.0, -1.0], [0.2, 1.0]], [[-1, 1], [1, 1]]])
    for phases in grasp.WARP_PHASES:
        env = grasp.GraspEnv(pixels=False, impl="warp", worlds=2, substeps=2, warp_phases=phases)
        state, step, rows = jax.jit(env.vmap_reset)(keys), jax.jit(env.vmap_step), []
        for a in actions:
            state = step(state, a)
            rows.append(jax.tree.map(np.asarray, (state.data, state.obs, state.metrics)))
        outs.append(rows)
    for a, b in zip(*outs, strict=True):
        jax.tree.map(np.testing.assert_array_equal, a, b)
    assert float(outs[0][-1][0].qpos[0, 0]) != float(outs[0][0][0].qpos[0, 0])  # it moved
    with pytest.raises(ValueError, match="unknown warp_phases"):
        grasp.GraspEnv(pixels=False, impl="warp", warp_phases="python")


@pytest.mark.xdist_group("warp")
def test_warp_graph_mode_reaches_the_model_that_warps_calls_read():
    """env.warp_graph picks the CUDA-graph mode every Warp call of the step captures with (MJX
    reads it from the model's opt); the CPU runs none of them, so only the plumbing is tested."""
    _warp_or_skip()
    import warp

    from cmc_jax import config as C
    from cmc_jax import train

    modes = warp.JaxCallableGraphMode
    # "default" is MJX's own choice: JAX's graphs on the CPU (where Warp's raise), WARP on a GPU.
    for name, mode in (("default", modes.JAX), ("staged", modes.WARP_STAGED)):
        cfg = C.replace(C.ci(), env={"task": "grasp", "impl": "warp", "warp_graph": name})
        env = train.make_env(cfg, pixels=False, worlds=2)
        assert env._mjx_model.opt._impl.graph_mode == mode
        assert not env._unrolled
    # ... and env.warp_phases how its phases run.
    cfg = C.replace(C.ci(), env={"task": "grasp", "impl": "warp", "warp_phases": "unrolled"})
    assert train.make_env(cfg, pixels=False, worlds=2)._unrolled
    with pytest.raises(ValueError, match="unknown warp_graph"):
        grasp.GraspEnv(pixels=False, impl="warp", warp_graph="jax")


def mjx_warp_per_world() -> int:
    from mujoco import mjx

    return int(mjx.make_data(grasp.GraspEnv(pixels=False).mj_model, impl="warp")._impl.naconmax)


@pytest.mark.xdist_group("warp")
def test_the_launch_census_counts_one_step_of_warps_kernels():
    """grasp_physics.launches counts what a step launches, not the warm-up step before it:
    each level of the kinematic tree (world, torso, upper arm, fingers: 4) launches the
    tree's accumulating kernels once a physics step, 3 phases x `substeps` a step, and grids
    the model leaves empty (no flex, no tendons) are counted apart; so are copies and zeroings.
    wp.launch, wp.copy and the arrays' zero_ and fill_ come back."""
    _warp_or_skip()
    import warp as wp

    from experiments import grasp_physics

    before = wp.launch, wp.copy, wp.array.zero_, wp.array.fill_
    r = grasp_physics.launches({"substeps": 2}, worlds=1, steps=1)
    assert (wp.launch, wp.copy, wp.array.zero_, wp.array.fill_) == before
    assert r["physics_steps_per_step"] == 6
    for tree_kernel in ("_crb_accumulate", "_cfrc_backward", "_subtree_com_acc"):
        assert r["kernels"][tree_kernel] == 4 * 6
    assert r["kernels"]["_next_position"] == 6  # the integrator: once a physics step
    assert r["launches_per_step"] == pytest.approx(sum(r["kernels"].values()), abs=0.1)
    assert r["empty_per_step"] > 0 and not any("flex" in k for k in r["kernels"])
    # The integrator keeps qacc as the next warm start: one copy a physics step; the solver
    # zeroes two of its arrays a physics step. Both by the MuJoCo Warp function that asked.
    assert r["copies"]["forward._advance"] == 6 and r["zeroings"]["solver._solve"] == 12
    assert r["copies_per_step"] == sum(r["copies"].values())
    assert r["zeroings_per_step"] == sum(r["zeroings"].values())
