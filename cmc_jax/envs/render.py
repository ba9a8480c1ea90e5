"""EGL renderer bridge: MuJoCo's OpenGL renderer behind a `jax.pure_callback`.

`Renderer.render(qpos, mocap_pos)` is written for one world and is traceable: it can sit inside
`jit`, `vmap` and `lax.scan`. Under `vmap` the host callback receives the whole batch at once
(`vmap_method="broadcast_all"`) and renders every world of it, one after another. Only qpos and
mocap_pos cross to the host; only uint8 images come back.

Threading: a GL context is current on one thread only, and XLA runs host callbacks on its own
threads, so a context made on the caller's thread fails inside the callback with EGL_BAD_ACCESS.
Every `mujoco.Renderer` therefore lives on one dedicated render thread (`_RENDER_THREAD`), which
creates them lazily, one per (model, height, width), and reuses them; the callback submits the
batch there and waits.
"""

from __future__ import annotations

import copy
import hashlib
import os
import threading
from concurrent.futures import ThreadPoolExecutor
from concurrent.futures import TimeoutError as FutureTimeout
from dataclasses import dataclass

# mujoco picks its GL backend once, when it is first imported.
os.environ.setdefault("MUJOCO_GL", "egl")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

QUALITIES = ("fast", "high")

_INSTALL_HINT = (
    "MuJoCo rendering needs OpenGL through EGL. Set MUJOCO_GL=egl in the environment before "
    "mujoco is first imported (cmc_jax.envs sets it by default). On a CPU machine install Mesa's "
    "EGL: `apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri`. On a GPU machine the NVIDIA "
    "driver's EGL vendor file must be present (/usr/share/glvnd/egl_vendor.d/10_nvidia.json, from "
    "the driver's libnvidia-gl package) together with libegl1. Without a display stack, build the "
    "env with pixels=False."
)

_RENDER_THREAD = ThreadPoolExecutor(max_workers=1, thread_name_prefix="cmc-render")


@dataclass
class _Scene:
    """Everything one (model, height, width) needs on the render thread. Never touched elsewhere."""

    model: mujoco.MjModel
    data: mujoco.MjData
    renderer: mujoco.Renderer


_SCENES: dict[tuple[str, int, int], _Scene] = {}


def _model_digest(model: mujoco.MjModel) -> str:
    """Content hash, so that equal models (an env built twice) share one GL renderer."""
    buf = np.empty(mujoco.mj_sizeModel(model), np.uint8)
    mujoco.mj_saveModel(model, None, buf)
    return hashlib.sha1(buf.tobytes()).hexdigest()


def _open_scene(key: tuple[str, int, int], model: mujoco.MjModel) -> _Scene:
    """Runs on the render thread: create (once) and return the scene for `key`."""
    if key not in _SCENES:
        _, height, width = key
        renderer = mujoco.Renderer(model, height, width)
        _SCENES[key] = _Scene(model=model, data=mujoco.MjData(model), renderer=renderer)
    return _SCENES[key]


def _draw(
    key: tuple[str, int, int], camera: int, qpos: np.ndarray, mocap_pos: np.ndarray
) -> np.ndarray:
    """Runs on the render thread: one frame per row of qpos [N, nq] / mocap_pos [N, nmocap, 3]."""
    scene = _SCENES[key]
    _, height, width = key
    out = np.empty((qpos.shape[0], height, width, 3), np.uint8)
    for i in range(qpos.shape[0]):
        scene.data.qpos[:] = qpos[i]
        scene.data.mocap_pos[:] = mocap_pos[i]
        # Kinematics places bodies; camlight places cameras and lights (without it the frame is
        # black). Velocities, forces and the rest of mj_forward do not change the picture.
        mujoco.mj_kinematics(scene.model, scene.data)
        mujoco.mj_camlight(scene.model, scene.data)
        scene.renderer.update_scene(scene.data, camera=camera)
        scene.renderer.render(out=out[i])
    return out


def _close_all() -> None:
    """Runs on the render thread: free every GL context where it is current."""
    for scene in _SCENES.values():
        scene.renderer.close()
    _SCENES.clear()


def _shutdown() -> None:
    if _SCENES:
        _RENDER_THREAD.submit(_close_all).result(timeout=30)


# `atexit` handlers run after concurrent.futures has stopped accepting work, too late to reach the
# render thread; threading's exit hooks run before, in reverse order of registration, so this one
# runs while the executor (registered when concurrent.futures.thread was imported) still works.
# Without it, Renderer.__del__ runs during interpreter teardown and prints a TypeError.
threading._register_atexit(_shutdown)


class Renderer:
    """Renders the observation s_t (an RGB image) of one world from its positions.

    One object per (model, camera, image size, quality). The object holds no GL state itself; the
    GL renderer it draws with lives on the render thread, shared by every equal model and size.
    """

    def __init__(
        self,
        mj_model: mujoco.MjModel,
        height: int = 84,
        width: int = 84,
        camera: str | int = 0,
        quality: str = "fast",
        timeout_s: float = 120.0,
    ) -> None:
        """Build the renderer and draw one test frame, so a broken EGL setup fails here.

        Args:
          mj_model: the model to draw; copied, never modified.
          height, width: image size in pixels.
          camera: name or id of a camera of the model.
          quality: "fast" (no shadow map: ~10x cheaper under Mesa's CPU rasterizer) or "high".
          timeout_s: how long construction waits for EGL before it gives up.

        Raises:
          ValueError: unknown quality or camera.
          RuntimeError: EGL cannot be initialised (the message says what to install).
        """
        if quality not in QUALITIES:
            raise ValueError(f"render quality must be one of {QUALITIES}, got {quality!r}")
        if isinstance(camera, str):
            cam_id = mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
            if cam_id < 0:
                raise ValueError(f"the model has no camera named {camera!r}")
        else:
            cam_id = int(camera)
            if not 0 <= cam_id < mj_model.ncam:
                raise ValueError(f"camera id {cam_id} out of range [0, {mj_model.ncam})")

        model = copy.deepcopy(mj_model)
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, height)
        if quality == "fast":
            model.vis.quality.shadowsize = 0
            model.light_castshadow[:] = 0

        self.height, self.width, self.camera = height, width, cam_id
        self._nq, self._nmocap = mj_model.nq, mj_model.nmocap
        self._key = (_model_digest(model), height, width)
        self._check_egl(model, timeout_s)

    def _check_egl(self, model: mujoco.MjModel, timeout_s: float) -> None:
        backend = getattr(getattr(mujoco, "GLContext", None), "__module__", None)
        if backend != "mujoco.egl":
            raise RuntimeError(
                f"mujoco was imported with GL backend {backend!r}, not EGL "
                f"(MUJOCO_GL={os.environ.get('MUJOCO_GL')!r}). {_INSTALL_HINT}"
            )
        zeros_q = np.zeros((1, self._nq))
        zeros_m = np.zeros((1, self._nmocap, 3))

        def first_frame() -> np.ndarray:
            _open_scene(self._key, model)
            return _draw(self._key, self.camera, zeros_q, zeros_m)

        future = _RENDER_THREAD.submit(first_frame)
        try:
            future.result(timeout=timeout_s)
        except FutureTimeout as e:
            raise RuntimeError(
                f"EGL initialisation did not finish within {timeout_s} s. {_INSTALL_HINT}"
            ) from e
        except Exception as e:
            raise RuntimeError(
                f"EGL rendering failed ({type(e).__name__}: {e}). {_INSTALL_HINT}"
            ) from e

    def render_batch(self, qpos: np.ndarray, mocap_pos: np.ndarray) -> np.ndarray:
        """qpos [..., nq], mocap_pos [..., nmocap, 3] -> uint8 [..., H, W, 3]. Host side.

        Note that this is NOT a traceable method: it blocks until the render thread has drawn
        every world of the batch. `render` is its traceable face.
        """
        qpos = np.asarray(qpos)
        batch = qpos.shape[:-1]
        n = int(np.prod(batch))
        q = qpos.reshape(n, self._nq)
        # broadcast_all gives mocap_pos the same batch dims; broadcast_to also covers direct calls.
        m = np.broadcast_to(np.asarray(mocap_pos), (*batch, self._nmocap, 3)).reshape(
            n, self._nmocap, 3
        )
        frames = _RENDER_THREAD.submit(_draw, self._key, self.camera, q, m).result()
        return frames.reshape(*batch, self.height, self.width, 3)

    def render(self, qpos: jax.Array, mocap_pos: jax.Array) -> jax.Array:
        """s_t of one world: qpos [nq], mocap_pos [nmocap, 3] (may be [0, 3]) -> uint8 [H, W, 3].

        Traceable. Under vmap the callback gets the whole batch (broadcast_all) and draws it in one
        trip to the render thread.
        """
        out = jax.ShapeDtypeStruct((self.height, self.width, 3), jnp.uint8)
        return jax.pure_callback(
            self.render_batch,
            out,
            jnp.asarray(qpos).reshape(self._nq),
            jnp.asarray(mocap_pos).reshape(self._nmocap, 3),
            vmap_method="broadcast_all",
        )
