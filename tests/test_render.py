"""The EGL renderer bridge on a tiny scene (no MJX, so nothing here compiles for long)."""

import os
import time
from concurrent.futures import ThreadPoolExecutor

os.environ.setdefault("MUJOCO_GL", "egl")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from cmc_jax.envs import render  # noqa: E402

# A white paddle on a hinge over a dark floor, a red mocap ball, a camera looking down, an oblique
# light.
SCENE = """
<mujoco>
  <visual><headlight ambient="0.4 0.4 0.4" diffuse="0.4 0.4 0.4"/></visual>
  <worldbody>
    <light pos="0 0 2" dir="0.5 0 -1" directional="true"/>
    <geom type="plane" size="1 1 0.1" rgba="0.2 0.2 0.2 1"/>
    <camera name="top" pos="0 0 1.2" xyaxes="1 0 0 0 1 0" fovy="60"/>
    <body pos="0 0 0.25">
      <joint name="hinge" axis="0 0 1"/>
      <geom type="box" pos="0.25 0 0" size="0.25 0.04 0.02" rgba="0.9 0.9 0.9 1"/>
    </body>
    {mocap}
  </worldbody>
</mujoco>
"""
BALL = '<body name="ball" mocap="true" pos="0 0.3 0.05"><geom size="0.06" rgba="1 0 0 1"/></body>'


@pytest.fixture(scope="module")
def model():
    return mujoco.MjModel.from_xml_string(SCENE.format(mocap=BALL))


@pytest.fixture(scope="module")
def renderer(model):
    return render.Renderer(model, 32, 32, camera="top")


def _red_centroid(img):
    red = (img[..., 0] > 120) & (img[..., 1] < 60) & (img[..., 2] < 60)
    rows, cols = np.nonzero(red)
    return np.array([rows.mean(), cols.mean()])


def test_frame_is_lit_and_shows_the_scene(renderer):
    img = renderer.render_batch(np.zeros(1), np.array([[0.0, 0.3, 0.05]]))
    assert img.shape == (32, 32, 3) and img.dtype == np.uint8
    # mj_kinematics alone leaves the camera unplaced and the frame black; camlight must have run.
    assert img.max() > 150
    white = (img.min(axis=-1) > 150).sum()
    assert white > 10, "the paddle should be visible"


def test_jit_vmap_scan_renders_every_world(renderer):
    def episode(angle, ball):
        def body(a, _):
            return a + 0.5, renderer.render(a[None], ball[None])

        return jax.lax.scan(body, angle, None, length=2)[1]

    angles = jnp.array([2.0, 1.0, 0.0])
    balls = jnp.array([[0.3, 0.0, 0.05], [0.0, 0.3, 0.05], [-0.3, 0.0, 0.05]])
    frames = np.asarray(jax.jit(jax.vmap(episode))(angles, balls))
    assert frames.shape == (3, 2, 32, 32, 3) and frames.dtype == np.uint8
    for i in range(3):
        for j in range(i):
            assert not np.array_equal(frames[i, 0], frames[j, 0])
        assert not np.array_equal(frames[i, 0], frames[i, 1])
    # The same positions drawn directly on the host give the same pixels.
    direct = renderer.render_batch(np.asarray(angles)[:, None] + 0.5, np.asarray(balls)[:, None])
    np.testing.assert_array_equal(frames[:, 1], direct)
    # Camera x is world x and camera y is world y (image rows grow toward -y).
    np.testing.assert_allclose(
        _red_centroid(frames[0, 0])[1], 16 + 0.3 / 1.15 * 16 * 3**0.5, atol=1
    )
    assert _red_centroid(frames[1, 0])[0] < 10 and _red_centroid(frames[2, 0])[1] < 10


def test_nested_vmap_and_unbatched_mocap(renderer):
    angles = jnp.arange(6.0).reshape(2, 3)
    ball = jnp.array([[0.0, 0.3, 0.05]])
    fn = jax.jit(jax.vmap(jax.vmap(lambda a: renderer.render(a[None], ball))))
    frames = np.asarray(fn(angles))
    assert frames.shape == (2, 3, 32, 32, 3)
    assert not np.array_equal(frames[0, 0], frames[1, 2])


def test_model_without_mocap():
    model = mujoco.MjModel.from_xml_string(SCENE.format(mocap=""))
    r = render.Renderer(model, 24, 24, camera=0)
    img = np.asarray(jax.jit(r.render)(jnp.zeros(1), jnp.zeros((0, 3))))
    assert img.shape == (24, 24, 3) and img.max() > 150


def test_callback_from_a_foreign_thread(renderer):
    # XLA may run the callback on any of its threads; a GL context made on the calling thread
    # fails there with EGL_BAD_ACCESS. The render thread makes every thread look the same.
    fn = jax.jit(lambda a: renderer.render(a[None], jnp.array([[0.0, 0.3, 0.05]])))
    with ThreadPoolExecutor(1) as pool:
        img = pool.submit(lambda: np.asarray(fn(jnp.float32(0.3)))).result()
    assert img.max() > 150


def test_equal_models_share_one_gl_renderer(model):
    a = render.Renderer(model, 16, 16, camera="top")
    b = render.Renderer(mujoco.MjModel.from_xml_string(SCENE.format(mocap=BALL)), 16, 16)
    assert a._key == b._key
    assert sum(key == a._key for _, key in render._SCENES) == 1


def test_quality_works_on_a_copy(model):
    fast = render.Renderer(model, 32, 32, quality="fast")
    high = render.Renderer(model, 32, 32, quality="high")
    assert fast._key != high._key
    assert model.vis.quality.shadowsize > 0 and model.light_castshadow.all()
    # The oblique light casts the paddle's shadow on the floor only with the shadow map.
    q, ball = np.array([0.5]), np.array([[0.0, 0.3, 0.05]])
    shade = fast.render_batch(q, ball).astype(int).sum(-1) - high.render_batch(q, ball).sum(-1)
    assert (shade > 30).sum() >= 5


def test_bad_arguments(model):
    with pytest.raises(ValueError, match="quality"):
        render.Renderer(model, quality="ultra")
    with pytest.raises(ValueError, match="no camera"):
        render.Renderer(model, camera="side")


def test_egl_failure_is_a_clear_error(model, monkeypatch):
    def broken(*args, **kwargs):
        raise RuntimeError("eglInitialize failed: EGL_NOT_INITIALIZED")

    monkeypatch.setattr(render.mujoco, "Renderer", broken)
    with pytest.raises(RuntimeError, match="libegl1 libegl-mesa0 libgl1-mesa-dri") as err:
        render.Renderer(model, 19, 23)
    assert "MUJOCO_GL=egl" in str(err.value) and "EGL_NOT_INITIALIZED" in str(err.value)


def test_egl_hang_is_a_clear_error(model, monkeypatch):
    def stuck(*args, **kwargs):
        time.sleep(0.5)
        raise RuntimeError("never came up")

    monkeypatch.setattr(render.mujoco, "Renderer", stuck)
    with pytest.raises(RuntimeError, match="did not finish"):
        render.Renderer(model, 19, 21, timeout_s=0.05)
    render._RENDER_THREAD.submit(lambda: None).result()


def test_non_egl_backend_is_refused(model, monkeypatch):
    class OSMesaContext:
        __module__ = "mujoco.osmesa"

    monkeypatch.setattr(render.mujoco, "GLContext", OSMesaContext)
    with pytest.raises(RuntimeError, match="MUJOCO_GL=egl"):
        render.Renderer(model, 16, 16)


# -- tiled drawing ------------------------------------------------------------------------------


def _frames(renderer, qpos, mocap_pos, draw):
    """render_batch with renderer.draw = draw, restored afterwards (env renderers are shared)."""
    before, renderer.draw = renderer.draw, draw
    try:
        return renderer.render_batch(qpos, mocap_pos)
    finally:
        renderer.draw = before


def _random_poses(model, n, seed):
    """n poses: hinges uniform in their range (else +-pi/2), free bodies nudged in xy, mocap
    bodies moved up to 0.25 m in xy (the benchmark's poses)."""
    from experiments.render_bench import random_poses

    return random_poses(model, n, seed)


@pytest.fixture(scope="module")
def reach_env():
    from cmc_jax import envs

    return envs.make("reach", pixels=True, image_height=32, image_width=32)


@pytest.fixture(scope="module")
def grasp_env():
    from cmc_jax import envs

    return envs.make("grasp", pixels=True)  # its own 32 x 64 camera


def test_grid_is_near_square_and_within_the_cap():
    assert render._grid(1, 84, 84, 4096) == (1, 1)
    assert render._grid(7, 84, 84, 4096) == (3, 3)
    assert render._grid(256, 84, 84, 4096) == (16, 16)
    assert render._grid(5000, 84, 84, 4096) == (48, 48)  # 2304 a pass, 3 passes
    assert render._grid(7, 32, 32, 80) == (2, 2)
    assert render._grid(10, 4096, 1, 4096) == (1, 10)  # tall images: one row
    assert render._grid(5, 5000, 5000, 4096) == (1, 1)  # bigger than the cap: one at a time
    for n in (2, 3, 17, 100, 999):
        for h, w, side in ((32, 64, 200), (84, 84, 4096), (120, 30, 500)):
            rows, cols = render._grid(n, h, w, side)
            assert rows * cols >= min(n, (side // w) * (side // h))
            assert cols * w <= side and rows * h <= side


def test_tiled_reach_frames_equal_frame_by_frame(reach_env):
    r = reach_env.renderer
    assert r.draw == "tiled"  # the default
    q, m = _random_poses(reach_env.mj_model, 7, seed=0)
    tiled, frame = _frames(r, q, m, "tiled"), _frames(r, q, m, "frame")
    assert tiled.shape == (7, 32, 32, 3)
    # Drawn the same way at the same viewport and resolved the same way: bit-identical.
    np.testing.assert_array_equal(tiled, frame)
    assert tiled.max() > 150
    assert all(not np.array_equal(tiled[i], tiled[j]) for i in range(7) for j in range(i))


def test_tiled_grasp_frames_equal_frame_by_frame(grasp_env):
    r = grasp_env.renderer
    q, m = _random_poses(grasp_env.mj_model, 5, seed=1)
    tiled, frame = _frames(r, q, m, "tiled"), _frames(r, q, m, "frame")
    assert tiled.shape == (5, 32, 64, 3)
    np.testing.assert_array_equal(tiled, frame)


def test_tiled_with_shadows_equals_frame_by_frame(model):
    # quality="high": mjr_render draws the shadow map into its own framebuffer mid-frame.
    high = render.Renderer(model, 32, 32, camera="top", quality="high")
    q, ball = np.array([[0.0], [0.7], [2.0]]), np.array([[[0.0, 0.3, 0.05]]] * 3)
    np.testing.assert_array_equal(_frames(high, q, ball, "tiled"), _frames(high, q, ball, "frame"))


def test_batches_of_several_passes_equal_frame_by_frame(reach_env, grasp_env, monkeypatch):
    monkeypatch.setattr(render, "MAX_ATLAS_SIDE", 80)  # 2 x 2 tiles of 32 x 32: 4 + 3 worlds
    q, m = _random_poses(reach_env.mj_model, 7, seed=2)
    r = reach_env.renderer
    np.testing.assert_array_equal(_frames(r, q, m, "tiled"), _frames(r, q, m, "frame"))
    monkeypatch.setattr(render, "MAX_ATLAS_SIDE", 100)  # 3 x 1 tiles of 32 x 64: 3 + 3 + 1
    assert render._grid(7, 32, 64, 100) == (3, 1)
    q, m = _random_poses(grasp_env.mj_model, 7, seed=3)
    r = grasp_env.renderer
    np.testing.assert_array_equal(_frames(r, q, m, "tiled"), _frames(r, q, m, "frame"))
    # Nested batch dims come back as they went in.
    q6, m6 = q[:6].reshape(2, 3, -1), m[:6].reshape(2, 3, *m.shape[1:])
    assert _frames(r, q6, m6, "tiled").shape == (2, 3, 32, 64, 3)


def test_tiles_do_not_bleed_into_each_other(reach_env):
    # A: the arm stretched along +x and the target on the far side; B: folded, target at right.
    base = reach_env.mj_model.body_pos[reach_env.mj_model.body("target").id]
    qa, ma = np.zeros(3), (base + [-0.3, 0.25, 0])[None]
    qb, mb = np.array([1.5, 1.5, 1.5]), (base + [0.1, -0.25, 0])[None]
    r = reach_env.renderer
    a, b = r.render_batch(qa, ma), r.render_batch(qb, mb)  # one world: drawn frame by frame
    assert (np.abs(a.astype(int) - b).max(-1) > 60).sum() > 40, "A and B should look different"
    q, m = np.stack([qa, qb, qb, qa]), np.stack([ma, mb, mb, ma])
    tiled = _frames(r, q, m, "tiled")
    for got, want in zip(tiled, [a, b, b, a], strict=True):
        np.testing.assert_array_equal(got, want)
    # "viewport" draws each world straight into its tile: the tile offset moves window coordinates
    # by up to one subpixel step, so a few edge pixels differ, by at most a fraction of the edge's
    # contrast. A tile wiped or overdrawn by its neighbour would differ in hundreds of pixels.
    viewport = _frames(r, q, m, "viewport")
    for got, want in zip(viewport, [a, b, b, a], strict=True):
        diff = np.abs(got.astype(int) - want).max(-1)
        assert (diff > 0).sum() <= 10 and diff.max() <= 64


def test_draw_mode_is_checked(model):
    with pytest.raises(ValueError, match="draw"):
        render.Renderer(model, 16, 16, draw="parallel")
    r = render.Renderer(model, 16, 16)
    r.draw = "parallel"
    with pytest.raises(ValueError, match="draw"):
        r.render_batch(np.zeros((2, 1)), np.zeros((2, 1, 3)))


# -- several render threads ---------------------------------------------------------------------


def test_threads_draw_the_same_frames(reach_env, grasp_env):
    # Each thread draws its own contiguous part of the batch with its own GL contexts and MjData;
    # the pixels must not depend on how many threads drew them, nor on which world went where.
    for env, n, seed in ((reach_env, 7, 4), (grasp_env, 5, 5)):
        q, m = _random_poses(env.mj_model, n, seed=seed)
        base = env.renderer
        one = base.render_batch(q, m)
        for threads in (2, 3, n + 2):  # n + 2: more threads than worlds (each draws one or none)
            r = render.Renderer(env.mj_model, base.height, base.width, camera=base.camera)
            r.threads = threads
            np.testing.assert_array_equal(r.render_batch(q, m), one)
            assert {i for i, key in render._SCENES if key == r._key} >= set(range(min(threads, n)))
    assert not np.array_equal(one[0], one[1])


def test_threads_under_jit_vmap_and_bad_counts(model):
    r1 = render.Renderer(model, 24, 24, camera="top")
    r3 = render.Renderer(model, 24, 24, camera="top", threads=3)
    angles = jnp.linspace(-1.0, 1.0, 5)[:, None]
    balls = jnp.zeros((5, 1, 3)).at[:, 0, 1].set(jnp.linspace(-0.3, 0.3, 5))
    outs = [np.asarray(jax.jit(jax.vmap(r.render))(angles, balls)) for r in (r1, r3)]
    np.testing.assert_array_equal(outs[1], outs[0])
    assert r3.render_batch(np.zeros((0, 1)), np.zeros((0, 1, 3))).shape == (0, 24, 24, 3)
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="threads"):
            render.Renderer(model, 24, 24, threads=bad)
