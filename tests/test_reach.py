"""The reach task (Sec. V-A); its wrappers are test_wrappers.py.

Compiling an MJX step costs seconds on CPU, so the envs and their jitted functions are module
fixtures, each compiled once and shared by the tests.
"""

import math
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from cmc_jax import envs  # noqa: E402
from cmc_jax.envs import base, reach  # noqa: E402

# One xdist worker for the module, so that each fixture's program compiles once, not once a worker.
pytestmark = pytest.mark.xdist_group("reach_env")
T = 4


@pytest.fixture(scope="module")
def pix_env():
    return envs.make("reach", episode_length=T)


@pytest.fixture(scope="module")
def pix_fns(pix_env):
    traces = {"step": 0}

    def counted_step(state, action):
        traces["step"] += 1
        return pix_env.step(state, action)

    return jax.jit(jax.vmap(pix_env.reset)), jax.jit(jax.vmap(counted_step)), traces


@pytest.fixture(scope="module")
def rollout(pix_env):
    """jit(vmap(reset + scan of T steps)): the shape of a training episode."""

    def episode(key, actions):
        def body(state, action):
            state = pix_env.step(state, action)
            return state, state

        first = pix_env.reset(key)
        return first, jax.lax.scan(body, first, actions)[1]

    return jax.jit(jax.vmap(episode))


@pytest.fixture(scope="module")
def dense_env():
    return reach.ReachEnv(reward="dense", pixels=False, episode_length=5)


@pytest.fixture(scope="module")
def dense_step(dense_env):
    return jax.jit(dense_env.step)


@pytest.fixture(scope="module")
def dense_resets(dense_env):
    """1000 reset states (one jitted, vmapped call); eager reset would dispatch op by op."""
    return jax.jit(jax.vmap(dense_env.reset))(jax.random.split(jax.random.PRNGKey(9), 1000))


@pytest.fixture(scope="module")
def dense_state(dense_resets):
    return jax.tree.map(lambda x: x[0], dense_resets)


@pytest.fixture(scope="module")
def reachable_cells():
    """Occupancy grid (5 mm cells) of 1M forward-kinematics samples with |q_i| <= pi/2."""
    lengths = np.array([0.30, 0.16, 0.08])
    rng = np.random.default_rng(0)
    q = rng.uniform(-np.pi / 2, np.pi / 2, (1_000_000, 3))
    phi = np.cumsum(q, axis=1)
    xy = np.stack([(lengths * np.cos(phi)).sum(1), (lengths * np.sin(phi)).sum(1)], 1)
    bins = 2 * 108
    counts, _, _ = np.histogram2d(xy[:, 0], xy[:, 1], bins=bins, range=[[-0.54, 0.54]] * 2)
    return counts > 0, 1.08 / bins


def _settled(state, q, target_xy, time=0.0):
    """The state with the arm at rest at q (targets u = q) and the target at target_xy."""
    data = state.data
    mocap = data.mocap_pos.at[0, :2].set(target_xy)
    data = data.replace(
        qpos=jnp.asarray(q, jnp.float32),
        ctrl=jnp.asarray(q, jnp.float32),
        qvel=jnp.zeros(3),
        mocap_pos=mocap,
        time=jnp.float32(time),
    )
    return state.replace(data=data)


def test_registry_and_properties(pix_env):
    assert isinstance(pix_env, reach.ReachEnv) and isinstance(pix_env, base.Env)
    assert pix_env.action_size == 3 and pix_env.episode_length == T
    assert pix_env.observation_size == {"pixels/view_0": (84, 84, 3), "state": (10,)}
    assert reach.ReachEnv(pixels=False).observation_size == {"state": (10,)}
    assert reach.ReachEnv(pixels=False).renderer is None
    assert math.isclose(pix_env.dt, 0.1)
    with pytest.raises(ValueError, match="reward"):
        reach.ReachEnv(reward="shaped", pixels=False)


def test_shapes_dtypes_under_jit_vmap(pix_fns):
    reset, step, _ = pix_fns
    state = reset(jax.random.split(jax.random.PRNGKey(0), 2))
    state = step(state, jnp.ones((2, 3)))
    assert state.obs["pixels/view_0"].shape == (2, 84, 84, 3)
    assert state.obs["pixels/view_0"].dtype == jnp.uint8
    assert state.obs["state"].shape == (2, 10) and state.obs["state"].dtype == jnp.float32
    for x in (state.reward, state.done, state.info["truncation"], *state.metrics.values()):
        assert x.shape == (2,) and x.dtype == jnp.float32
    assert set(state.metrics) == {"success", "distance", "reward/dense", "reward/sparse"}


def test_step_does_not_retrace(pix_fns):
    reset, step, traces = pix_fns
    state = step(reset(jax.random.split(jax.random.PRNGKey(1), 2)), jnp.zeros((2, 3)))
    assert traces["step"] == 1
    for i in range(3):
        state = step(state, jnp.full((2, 3), 0.3 * i - 0.5, jnp.float32))
    assert traces["step"] == 1, "a step's output must be a valid input without re-tracing"


def test_determinism(pix_fns):
    reset, _, _ = pix_fns
    keys = jnp.stack([jax.random.PRNGKey(7), jax.random.PRNGKey(7)])
    a = reset(keys)
    b = reset(keys)
    np.testing.assert_array_equal(a.obs["pixels/view_0"], b.obs["pixels/view_0"])
    np.testing.assert_array_equal(a.obs["pixels/view_0"][0], a.obs["pixels/view_0"][1])
    c = reset(jax.random.split(jax.random.PRNGKey(8), 2))
    assert not np.array_equal(a.obs["pixels/view_0"][0], c.obs["pixels/view_0"][0])


def test_render_inside_jit_vmap_scan(rollout):
    keys = jax.random.split(jax.random.PRNGKey(2), 3)
    actions = jax.random.uniform(jax.random.PRNGKey(3), (3, T, 3), minval=-1, maxval=1)
    first, states = rollout(keys, actions)
    frames = np.asarray(states.obs["pixels/view_0"])
    assert frames.shape == (3, T, 84, 84, 3)
    for i in range(3):
        for j in range(i):
            assert not np.array_equal(frames[i, -1], frames[j, -1])
        assert not np.array_equal(frames[i, 0], frames[i, -1]), "the arm should move"
    _, again = rollout(keys, actions)
    np.testing.assert_array_equal(frames, again.obs["pixels/view_0"])
    # The episode ends at T, truncated unless that last step succeeded.
    assert (states.done[:, -1] == 1).all()
    np.testing.assert_array_equal(
        states.info["truncation"][:, -1], 1 - states.metrics["success"][:, -1]
    )


def _project(model, data, cam_id, point, height, width):
    """Pixel (row, col) of a world point through a MuJoCo camera (looks along its -z, y up)."""
    p_cam = data.cam_xmat[cam_id].reshape(3, 3).T @ (point - data.cam_xpos[cam_id])
    f = 0.5 * height / math.tan(math.radians(model.cam_fovy[cam_id]) / 2)
    col = width / 2 + f * p_cam[0] / -p_cam[2]
    row = height / 2 - f * p_cam[1] / -p_cam[2]
    return np.array([row, col]) - 0.5


def test_red_pixels_are_at_the_projected_target(pix_env, rollout):
    keys = jax.random.split(jax.random.PRNGKey(4), 3)
    actions = jax.random.uniform(jax.random.PRNGKey(5), (3, T, 3), minval=-1, maxval=1)
    first, states = rollout(keys, actions)
    m = pix_env.mj_model
    d = mujoco.MjData(m)
    cam = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, reach.CAMERA)
    top = m.geom_size[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "target"), 1]
    qpos = np.concatenate([first.data.qpos[:, None], states.data.qpos], 1).reshape(-1, 3)
    mocap = np.concatenate([first.data.mocap_pos[:, None], states.data.mocap_pos], 1)
    frames = np.concatenate([first.obs["pixels/view_0"][:, None], states.obs["pixels/view_0"]], 1)
    for q, mp, img in zip(
        qpos, mocap.reshape(-1, 1, 3), frames.reshape(-1, 84, 84, 3), strict=True
    ):
        d.qpos[:], d.mocap_pos[:] = q, mp
        mujoco.mj_forward(m, d)
        red = (img[..., 0] > 120) & (img[..., 1] < 60) & (img[..., 2] < 60)
        assert red.sum() >= 10, "the target should be clearly visible"
        centroid = np.argwhere(red).mean(0)
        expected = _project(m, d, cam, mp[0] + [0, 0, top], 84, 84)
        np.testing.assert_allclose(centroid, expected, atol=1.5)


def test_forward_kinematics_matches_mujoco(pix_env):
    m = pix_env.mj_model
    d = mujoco.MjData(m)
    site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "gripper")
    q = np.random.default_rng(0).uniform(-np.pi / 2, np.pi / 2, (20, 3))
    fk = reach.forward_kinematics(jnp.asarray(q), pix_env._link_lengths, pix_env._base_xy)
    for qi, xy in zip(q, np.asarray(fk), strict=True):
        d.qpos[:] = qi
        mujoco.mj_kinematics(m, d)
        np.testing.assert_allclose(xy, d.site_xpos[site, :2], atol=1e-6)
        # c^g and c^t share a height, so the planar distance is the Euclidean one.
        assert math.isclose(d.site_xpos[site, 2], pix_env._plane_z, abs_tol=1e-9)


def _dilate(mask):
    """Cells of mask and their 8 neighbours."""
    padded = np.pad(mask, 1)
    n, m = mask.shape
    return np.any([padded[i : i + n, j : j + m] for i in range(3) for j in range(3)], axis=0)


def _has_ik_witness(p, lengths, slack=1e-5):
    """For each point p [N, 2]: joint angles within +-(pi/2 + slack) reaching p within 10 um.

    Scans q1 finely, solves the 2-link rest in closed form, and checks the answer through forward
    kinematics, so a wrong region formula cannot pass. The slack absorbs float32 rounding of
    points that is_reachable accepted at the region's edge.
    """
    l1, l2, l3 = lengths
    q1 = np.linspace(-np.pi / 2, np.pi / 2, 1441)  # holds is_reachable's 721 angles
    x = p[:, :1] * np.cos(q1) + p[:, 1:] * np.sin(q1) - l1
    y = -p[:, :1] * np.sin(q1) + p[:, 1:] * np.cos(q1)
    c3 = (x**2 + y**2 - l2**2 - l3**2) / (2 * l2 * l3)
    found = np.zeros(len(p), bool)
    for sign in (1.0, -1.0):
        q3 = sign * np.arccos(np.clip(c3, 0.0, 1.0))
        q2 = np.arctan2(y, x) - np.arctan2(l3 * np.sin(q3), l2 + l3 * np.cos(q3))
        q2 = (q2 + np.pi) % (2 * np.pi) - np.pi
        valid = (c3 >= -slack) & (c3 <= 1 + slack) & (np.abs(q2) <= np.pi / 2 + slack)
        i = np.argmax(valid, axis=1)
        rows = np.arange(len(p))
        q = np.stack([q1[i], q2[rows, i], q3[rows, i]], 1)
        phi = np.cumsum(q, axis=1)
        fk = np.stack([(lengths * np.cos(phi)).sum(1), (lengths * np.sin(phi)).sum(1)], 1)
        found |= valid.any(axis=1) & (np.linalg.norm(fk - p, axis=1) < 1e-5)
    return found


def test_zone_radius_and_area(dense_env, reachable_cells):
    occupied, cell = reachable_cells
    arm = dense_env.arm_length
    np.testing.assert_allclose(dense_env.link_lengths, [0.30, 0.16, 0.08], atol=1e-7)
    assert math.isclose(dense_env.zone_radius, 0.1 * arm)
    area = occupied.sum() * cell**2
    ratio = math.pi * dense_env.zone_radius**2 / area
    assert 0.015 <= ratio <= 0.025, ratio
    # The closed-form membership test agrees with the sampled region ...
    g = (np.arange(216) + 0.5) * cell - 0.54
    grid = np.stack(np.meshgrid(g, g, indexing="ij"), -1)
    inside = np.asarray(
        jax.jit(reach.is_reachable)(jnp.asarray(grid), dense_env._link_lengths, dense_env._base_xy)
    )
    assert abs(inside.sum() * cell**2 / area - 1) < 0.03
    assert not (occupied & ~_dilate(inside)).any(), "is_reachable missed part of the region"
    # ... and every point it accepts is reachable.
    some = grid[inside][:: inside.sum() // 1000]
    assert _has_ik_witness(some, dense_env.link_lengths).all()


def test_targets_cover_the_reachable_region(dense_env, dense_resets, reachable_cells):
    occupied, cell = reachable_cells
    states = dense_resets
    n = states.reward.shape[0]
    xy = np.asarray(states.data.mocap_pos[:, 0, :2], np.float64)
    assert np.allclose(states.data.mocap_pos[:, 0, 2], 0.05)
    assert _has_ik_witness(xy, dense_env.link_lengths).all(), "a target outside the region"
    # Uniform in area: shares of targets match shares of the region's area (4 sigma).
    g = (np.arange(216) + 0.5) * cell - 0.54
    cx, cy = np.meshgrid(g, g, indexing="ij")
    cells = np.stack([cx[occupied], cy[occupied]], -1)
    r_cells, r_xy = np.linalg.norm(cells, axis=1), np.linalg.norm(xy, axis=1)
    tol = 4 * math.sqrt(0.25 / n)
    for share, expected in [
        ((xy[:, 0] < 0).mean(), (cells[:, 0] < 0).mean()),
        ((xy[:, 1] > 0).mean(), 0.5),
        ((r_xy < np.median(r_cells)).mean(), 0.5),
    ]:
        assert abs(share - expected) < tol, (share, expected)
    arm = dense_env.arm_length
    assert r_xy.max() > 0.97 * arm and r_xy.min() < r_cells.min() + 0.05 * arm
    angle = np.abs(np.arctan2(xy[:, 1], xy[:, 0]))
    assert angle.max() > 0.95 * np.abs(np.arctan2(cells[:, 1], cells[:, 0])).max()
    # The arm starts at its home pose.
    np.testing.assert_allclose(states.data.qpos[0], reach.HOME_POSE, atol=1e-6)
    np.testing.assert_allclose(states.data.ctrl[0], reach.HOME_POSE, atol=1e-6)


def test_dense_and_sparse_rewards(dense_env, dense_step, dense_state, pix_env, pix_fns):
    q = jnp.array([0.3, -0.4, 0.5])
    grip = np.asarray(reach.forward_kinematics(q, dense_env._link_lengths, dense_env._base_xy))
    r = dense_env.zone_radius
    zero = jnp.zeros(3)
    cases = [(0.0, 1), (0.5 * r, 1), (0.98 * r, 1), (1.02 * r, 0), (3 * r, 0)]
    for offset, success in cases:
        s = _settled(dense_state, q, grip + offset * np.array([0.6, 0.8]))
        out = dense_step(s, zero)
        np.testing.assert_allclose(out.reward, 1.0 if success else -offset, atol=2e-5)
        np.testing.assert_allclose(out.metrics["distance"], offset, atol=2e-5)
        assert out.metrics["success"] == success and out.metrics["reward/sparse"] == success
        assert out.metrics["reward/dense"] == out.reward
        # Success terminates the episode; that is no truncation.
        assert out.done == success and out.info["truncation"] == 0
        np.testing.assert_allclose(out.data.qpos, q, atol=1e-6)
    # The pixel env is the sparse one; its compiled batch-2 step takes one world on, one off.
    reset, step, _ = pix_fns
    both = reset(jax.random.split(jax.random.PRNGKey(0), 2))
    on_off = jnp.asarray(grip + np.array([[0.0, 0.5 * r], [0.0, 1.5 * r]]))
    both = jax.vmap(_settled, in_axes=(0, None, 0))(both, q, on_off)
    out = step(both, jnp.zeros((2, 3)))
    np.testing.assert_array_equal(out.reward, [1.0, 0.0])
    np.testing.assert_array_equal(out.done, [1.0, 0.0])


def test_time_limit_truncates(dense_env, dense_step, dense_state):
    state = dense_state
    q = jnp.array([0.3, -0.4, 0.5])
    grip = np.asarray(reach.forward_kinematics(q, dense_env._link_lengths, dense_env._base_xy))
    last = (dense_env.episode_length - 1) * dense_env.dt
    far = _settled(state, q, grip + [0.3, 0.0], time=last)
    out = dense_step(far, jnp.zeros(3))
    assert out.done == 1 and out.info["truncation"] == 1
    early = dense_step(
        _settled(state, q, grip + [0.3, 0.0], time=last - dense_env.dt), jnp.zeros(3)
    )
    assert early.done == 0 and early.info["truncation"] == 0
    hit = dense_step(_settled(state, q, grip, time=last), jnp.zeros(3))
    assert hit.done == 1 and hit.info["truncation"] == 0


def test_twenty_degree_step_settles(dense_step, dense_state):
    state = dense_state
    home = np.array(reach.HOME_POSE)
    step = math.radians(20.0)
    # home is (-45, 90, 90) degrees: +1 on a joint at +90 is clipped to the joint range.
    s1 = dense_step(state, jnp.array([1.0, -1.0, 3.0]))
    np.testing.assert_allclose(s1.data.ctrl, home + [step, -step, 0.0], atol=1e-6)
    assert np.abs(np.degrees(s1.data.qpos - s1.data.ctrl)).max() < 1.0
    # A second step starts while the joints still move; it settles too.
    s2 = dense_step(s1, jnp.array([1.0, -1.0, -1.0]))
    np.testing.assert_allclose(s2.data.ctrl, home + [2 * step, -2 * step, -step], atol=1e-6)
    assert np.abs(np.degrees(s2.data.qpos - s2.data.ctrl)).max() < 1.0
    assert np.abs(s2.obs["state"][:3] - s2.data.qpos).max() == 0
    np.testing.assert_allclose(s2.obs["state"][3:6], s2.data.ctrl)


# Wrappers, on a tiny env whose state is a counter: every step adds the action to x and ends the
# episode (done) when x reaches 10.
