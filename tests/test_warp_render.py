"""env.renderer 'warp': MuJoCo Warp's ray tracer on the device (here its CPU kernels) against
MuJoCo's own kinematics and against the OpenGL frames of the same poses."""

import functools
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from cmc_jax import config as C  # noqa: E402
from cmc_jax import envs, train  # noqa: E402

pytest.importorskip("warp", reason="renderer 'warp' needs warp-lang (the ecosystem extra)")
from cmc_jax.envs.warp_render import WarpRenderer  # noqa: E402

# One worker draws them all (the renderer and its compiled kernels are shared, below); not the
# physics' "warp" group, whose kernels these tests never compile, so the two can run at once.
pytestmark = pytest.mark.xdist_group("warp_render")
N = 4


def _random_poses(m: mujoco.MjModel, seed: int):
    """N worlds' qpos and mocap_pos: every hinge uniform in its range (+-pi/2 if unlimited),
    the free joint (grasp's glass) at rest, the mocap target (reach's) anywhere near the arm."""
    rng = np.random.default_rng(seed)
    qpos = np.tile(m.qpos0, (N, 1))
    for j in np.flatnonzero(m.jnt_type == mujoco.mjtJoint.mjJNT_HINGE):
        lo, hi = m.jnt_range[j] if m.jnt_limited[j] else (-np.pi / 2, np.pi / 2)
        qpos[:, m.jnt_qposadr[j]] = rng.uniform(lo, hi, N)
    mocap = np.tile(m.body_pos[m.body_mocapid >= 0], (N, 1, 1))
    mocap[..., :2] += rng.uniform(-0.25, 0.25, (N, m.nmocap, 2))
    return jnp.asarray(qpos, jnp.float32), jnp.asarray(mocap, jnp.float32)


@functools.cache
def _setup(task: str):
    """The task's OpenGL env, a Warp renderer of the same camera, size and quality, N random
    poses, and the renderer's frames of a batch, jitted."""
    env = envs.make(task, pixels=True)
    r = env.renderer
    warp = WarpRenderer(env.mj_model, r.height, r.width, r.camera, "fast")  # the env's quality
    return env, warp, _random_poses(env.mj_model, 3), jax.jit(jax.vmap(warp.render))


def test_the_poses_are_mujocos_own_kinematics_and_camlight():
    # Bodies, camera and lights as mj_kinematics + mj_camlight place them on the host (grasp's
    # light is a spot light off the world origin, reach's a directional one straight down).
    for task in ("reach", "grasp"):
        env, warp, (qpos, mocap), _ = _setup(task)
        m = env.mj_model
        got = jax.jit(jax.vmap(warp._poses))(qpos, mocap)
        for i in range(N):
            d = mujoco.MjData(m)
            d.qpos[:], d.mocap_pos[:] = np.asarray(qpos[i]), np.asarray(mocap[i])
            mujoco.mj_kinematics(m, d)
            mujoco.mj_camlight(m, d)
            want = (
                d.geom_xpos,
                d.geom_xmat.reshape(-1, 3, 3),
                d.cam_xpos,
                d.cam_xmat.reshape(-1, 3, 3),
                d.light_xpos,
                d.light_xdir,
            )
            for g, w in zip(got, want, strict=True):
                np.testing.assert_allclose(np.asarray(g[i]), w, atol=2e-5)


def test_warp_frames_are_the_opengl_frames_of_the_same_pose_up_to_edges():
    for task, mean_max in (("reach", 2.0), ("grasp", 6.0)):
        env, _, (qpos, mocap), draw = _setup(task)
        gl = env.renderer.render_batch(np.asarray(qpos), np.asarray(mocap)).astype(int)
        w = np.asarray(draw(qpos, mocap))
        assert w.shape == gl.shape and w.dtype == np.uint8
        # Measured: mean |diff| 1.2 (reach) and 3.6 (grasp) of 255, the worst pixels at edges
        # (OpenGL multisamples, the ray tracer casts one ray a pixel). A swapped channel or the
        # wrong camera moves the mean by tens.
        diff = np.abs(w - gl)
        assert diff.mean() < mean_max, (task, diff.mean())
        for c in range(3):  # each channel on its own: red target, blue arm, yellow fingers
            assert np.abs(w[..., c].mean() - gl[..., c].mean()) < mean_max
        # Where the poses' OpenGL frames differ (the arm and target moved), the Warp frame is
        # its own pose's: wrong kinematics (the model's rest pose, another world's qpos) fails.
        for i in range(N):
            j = (i + 1) % N
            moved = np.abs(gl[i] - gl[j]).max(-1) > 48
            assert moved.sum() > 20
            own = (np.abs(w[i] - gl[i]).max(-1) > 48)[moved].mean()
            other = (np.abs(w[i] - gl[j]).max(-1) > 48)[moved].mean()
            # measured: own 0.04-0.31 (edges of the moved parts), other 0.86-1.0
            assert own < 0.45 and other > 0.75, (task, i, own, other)


def test_any_vmap_nesting_draws_the_same_frames_in_one_call():
    _, warp, (q, mp), draw = _setup("reach")
    flat = np.asarray(draw(q, mp))
    nested = jax.jit(jax.vmap(jax.vmap(warp.render)))(q.reshape(2, 2, -1), mp.reshape(2, 2, 1, 3))
    np.testing.assert_array_equal(np.asarray(nested).reshape(flat.shape), flat)
    one = np.asarray(jax.jit(warp.render)(q[2], mp[2]))
    np.testing.assert_array_equal(one, flat[2])
    # A shared (unbatched) target is every world's; a context for each batch size drawn (and
    # for the inner vmap's 2, which JAX traces once for the output's shape).
    shared = np.asarray(jax.jit(jax.vmap(warp.render, (0, None)))(q, mp[0]))
    np.testing.assert_array_equal(shared[0], flat[0])
    assert sorted(warp._contexts) == [1, 2, 4]


def test_the_config_picks_the_renderer_and_refuses_bad_choices():
    cfg = C.replace(C.ci(), env={"renderer": "warp"})
    env = train.make_env(cfg)  # the config's choice reaches the task (grasp's: test_tasks)
    assert isinstance(env.renderer, WarpRenderer)
    assert not isinstance(train.make_env(C.ci()).renderer, WarpRenderer)
    with pytest.raises(ValueError, match="unknown renderer"):
        C.replace(C.ci(), env={"renderer": "vulkan"})
    with pytest.raises(ValueError, match="'gl' renderer's"):
        C.replace(C.ci(), env={"renderer": "warp", "render_threads": 2})
    with pytest.raises(ValueError, match="unknown renderer"):
        envs.make("reach", pixels=True, renderer="vulkan")
    with pytest.raises(ValueError, match="render quality"):
        WarpRenderer(envs.make("reach", pixels=False).mj_model, 8, 8, 0, "ultra")
    # The env's observation is the Warp renderer's frame of its state: a reset of N worlds.
    env = envs.make("reach", pixels=True, renderer="warp")
    state = jax.jit(env.vmap_reset)(jax.random.split(jax.random.PRNGKey(0), N))
    frames = _setup("reach")[3](state.data.qpos, state.data.mocap_pos)
    np.testing.assert_array_equal(state.obs["pixels/view_0"], frames)
    assert state.obs["pixels/view_0"].dtype == jnp.uint8
