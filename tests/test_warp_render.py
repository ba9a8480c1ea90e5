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

pytestmark = pytest.mark.xdist_group("warp")  # one worker compiles Warp's kernels
N = 4


@functools.cache
def _poses(task: str, seed: int = 3):
    """The OpenGL env's state after a reset and two random steps of N worlds (arms moved)."""
    env = envs.make(task, pixels=True)
    state = jax.jit(env.vmap_reset)(jax.random.split(jax.random.PRNGKey(seed), N))
    step = jax.jit(env.vmap_step)
    for i in range(2):
        a = jax.random.uniform(jax.random.PRNGKey(100 + i), (N, env.action_size), minval=-1)
        state = step(state, a)
    return env, state


def test_the_poses_are_mujocos_own_kinematics_and_camlight():
    # Bodies, camera and lights as mj_kinematics + mj_camlight place them on the host, for the
    # grasp arm's poses (its light is a spot light off the world origin, reach's a directional
    # one straight down).
    for task in ("reach", "grasp"):
        env, state = _poses(task)
        m = env.mj_model
        r = WarpRenderer(m, 8, 8, env.renderer.camera)
        got = jax.jit(jax.vmap(r._poses))(state.data.qpos, state.data.mocap_pos)
        for i in range(N):
            d = mujoco.MjData(m)
            d.qpos[:] = np.asarray(state.data.qpos[i])
            d.mocap_pos[:] = np.asarray(state.data.mocap_pos[i])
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
        env, state = _poses(task)
        gl = np.asarray(state.obs["pixels/view_0"]).astype(int)
        r = env.renderer
        warp = WarpRenderer(env.mj_model, r.height, r.width, r.camera, "fast")
        w = np.asarray(jax.jit(jax.vmap(warp.render))(state.data.qpos, state.data.mocap_pos))
        assert w.shape == gl.shape and w.dtype == np.uint8
        # Measured: mean |diff| 1.2 (reach) and 3.6 (grasp) of 255, the worst pixels at edges
        # (OpenGL multisamples, the ray tracer casts one ray a pixel). A swapped channel, the
        # wrong camera or a missing shadow term moves the mean by tens.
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
            assert own < 0.3 and other > 0.7, (task, i, own, other)


def test_any_vmap_nesting_draws_the_same_frames_in_one_call():
    env, state = _poses("reach")
    r = env.renderer
    warp = WarpRenderer(env.mj_model, r.height, r.width, r.camera)
    q, mp = state.data.qpos, state.data.mocap_pos
    flat = np.asarray(jax.jit(jax.vmap(warp.render))(q, mp))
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
    for task in ("reach", "grasp"):
        cfg = C.replace(C.ci(), env={"task": task, "renderer": "warp"})
        assert isinstance(train.make_env(cfg).renderer, WarpRenderer)
    assert not isinstance(train.make_env(C.ci()).renderer, WarpRenderer)
    with pytest.raises(ValueError, match="unknown renderer"):
        C.replace(C.ci(), env={"renderer": "vulkan"})
    with pytest.raises(ValueError, match="'gl' renderer's"):
        C.replace(C.ci(), env={"renderer": "warp", "render_threads": 2})
    with pytest.raises(ValueError, match="unknown renderer"):
        envs.make("reach", pixels=True, renderer="vulkan")
    with pytest.raises(ValueError, match="render quality"):
        WarpRenderer(envs.make("reach", pixels=False).mj_model, 8, 8, 0, "ultra")
    # The episode program runs on Warp's frames: one ci reach step of 2 worlds, frames uint8.
    env = envs.make("reach", pixels=True, renderer="warp", image_height=16, image_width=16)
    s = jax.jit(env.vmap_reset)(jax.random.split(jax.random.PRNGKey(0), 2))
    s = jax.jit(env.vmap_step)(s, jnp.zeros((2, env.action_size)))
    assert s.obs["pixels/view_0"].shape == (2, 16, 16, 3)
    assert int(jnp.max(s.obs["pixels/view_0"])) > 100
