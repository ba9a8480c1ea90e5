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
    assert sum(key == a._key for key in render._SCENES) == 1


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
