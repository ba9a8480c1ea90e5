"""EGL renderer bridge: MuJoCo's OpenGL renderer behind a `jax.pure_callback`.

`Renderer.render(qpos, mocap_pos)` is written for one world and is traceable: it can sit inside
`jit`, `vmap` and `lax.scan`. Under `vmap` the host callback receives the whole batch at once
(`vmap_method="broadcast_all"`) and renders every world of it. Only qpos and mocap_pos cross to the
host; only uint8 images come back.

Threading: a GL context is current on one thread only, and XLA runs host callbacks on its own
threads, so a context made on the caller's thread fails inside the callback with EGL_BAD_ACCESS.
Every GL object (each `mujoco.Renderer`, each tiling context below) therefore lives on a
dedicated render thread (`_RENDER_THREAD`), which creates them lazily, one set per (model, height,
width), and reuses them; the callback submits the batch there and waits. Each draw makes its own
GL context current first, since several share the thread.

`Renderer(threads=N)` cuts a batch into N contiguous parts and draws each on a render thread of
its own (`_worker`), with its own GL contexts and MjData: what a frame costs is mostly the CPU's
scene building and GL calls, one world after another, so N threads of a many-core host draw N
worlds at once. Every world is drawn exactly as on one thread, so the pixels do not depend on N
(tests/test_render.py checks it).

Drawing (`Renderer.draw`; a batch of one world is always drawn "frame"):
  "frame"     one `mujoco.Renderer` frame after another: per world mj_kinematics, mj_camlight,
              update_scene and render, which ends in a synchronous glReadPixels, so the CPU waits
              for the GPU once per world. The reference.
  "tiled"     (default) every world is drawn exactly as "frame" draws it (MuJoCo's low-level API,
              the same scene options, camera, multisampling and a viewport at the origin of a
              height x width offscreen buffer), then resolved and copied on the GPU into its own
              tile of one large atlas framebuffer (two glBlitFramebuffer through PyOpenGL: MuJoCo's
              API has no GPU-side copy out of its offscreen buffer). The atlas is read back once
              per pass and cut into tiles. The pixels are those of "frame", bit for
              bit (tests/test_render.py checks it), with one readback per pass instead of per world.
  "viewport"  every world is drawn straight into its tile's viewport of one large multisampled
              offscreen buffer (mjr_render clears only its viewport, under a scissor), read back
              once per pass with mjr_readPixels. MuJoCo's API only and one blit fewer per world,
              but NOT bit-identical to "frame": the tile offset changes the float rounding of
              window coordinates by up to the rasterizer's subpixel step, which flips multisample
              coverage at a few edge pixels, more the farther the tile is from the origin (Mesa
              llvmpipe, reach and grasp at 84 x 84: up to 50/255 on ~0.03% of the pixels of 256
              worlds). Kept for comparison (experiments/render_bench.py).
  A pass holds up to (MAX_ATLAS_SIDE // width) x (MAX_ATLAS_SIDE // height) worlds in a near-square
  grid; bigger batches take several passes. The atlas grows to the largest grid asked for and stays.
"""

from __future__ import annotations

import copy
import hashlib
import math
import os
import threading
from concurrent.futures import ThreadPoolExecutor
from concurrent.futures import TimeoutError as FutureTimeout
from dataclasses import dataclass, field
from typing import Any

# mujoco picks its GL backend once, when it is first imported.
os.environ.setdefault("MUJOCO_GL", "egl")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

QUALITIES = ("fast", "high")
DRAW_MODES = ("tiled", "frame", "viewport")
MAX_ATLAS_SIDE = 4096
"""Largest side, in pixels, of the tiling framebuffer (also capped by GL_MAX_RENDERBUFFER_SIZE)."""
MAX_GEOM = 10000
"""Scene capacity, as `mujoco.Renderer` allocates it."""
# MuJoCo builds no font smaller than 100% (it rounds 50 up); the scene draws no text anyway.
FONT_SCALE = mujoco.mjtFontScale.mjFONTSCALE_100

_INSTALL_HINT = (
    "MuJoCo rendering needs OpenGL through EGL. Set MUJOCO_GL=egl in the environment before "
    "mujoco is first imported (cmc_jax.envs sets it by default). On a CPU machine install Mesa's "
    "EGL: `apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri`. On a GPU machine the NVIDIA "
    "driver's EGL vendor file must be present (/usr/share/glvnd/egl_vendor.d/10_nvidia.json, from "
    "the driver's libnvidia-gl package) together with libegl1. Without a display stack, build the "
    "env with pixels=False."
)

_LOCAL = threading.local()


def _new_worker(index: int) -> ThreadPoolExecutor:
    def name_it() -> None:
        _LOCAL.worker = index

    return ThreadPoolExecutor(1, thread_name_prefix=f"cmc-render-{index}", initializer=name_it)


_RENDER_THREAD = _new_worker(0)
_WORKERS: list[ThreadPoolExecutor] = [_RENDER_THREAD]
_WORKERS_LOCK = threading.Lock()


def _worker(index: int) -> ThreadPoolExecutor:
    """Render thread `index` (0: `_RENDER_THREAD`), started on first use."""
    with _WORKERS_LOCK:
        while len(_WORKERS) <= index:
            _WORKERS.append(_new_worker(len(_WORKERS)))
        return _WORKERS[index]


def _here() -> int:
    """The index of the render thread this runs on."""
    return _LOCAL.worker


@dataclass
class _Tiler:
    """One GL context drawing a batch into tiles ("tiled" or "viewport"). Render thread only."""

    mode: str
    gl: Any  # mujoco.GLContext
    con: mujoco.MjrContext
    scn: mujoco.MjvScene
    opt: mujoco.MjvOption
    cam: mujoco.MjvCamera
    gl_max_side: int  # GL_MAX_RENDERBUFFER_SIZE
    atlas: tuple[int, int] = (0, 0)  # (width, height) of the tile framebuffer now allocated


@dataclass
class _Scene:
    """Everything one (model, height, width) needs on the render thread. Never touched elsewhere."""

    model: mujoco.MjModel
    data: mujoco.MjData
    renderer: mujoco.Renderer
    tilers: dict[str, _Tiler] = field(default_factory=dict)


_SCENES: dict[tuple[int, tuple[str, int, int]], _Scene] = {}
"""Every render thread's scenes, by (thread index, key): each thread draws with its own."""


def _model_digest(model: mujoco.MjModel) -> str:
    """Content hash, so that equal models (an env built twice) share one GL renderer."""
    buf = np.empty(mujoco.mj_sizeModel(model), np.uint8)
    mujoco.mj_saveModel(model, None, buf)
    return hashlib.sha1(buf.tobytes()).hexdigest()


def _open_scene(key: tuple[str, int, int], model: mujoco.MjModel) -> _Scene:
    """Runs on a render thread: create (once) and return that thread's scene for `key`."""
    where = (_here(), key)
    if where not in _SCENES:
        _, height, width = key
        renderer = mujoco.Renderer(model, height, width)
        _SCENES[where] = _Scene(model=model, data=mujoco.MjData(model), renderer=renderer)
    return _SCENES[where]


def _pose(scene: _Scene, qpos: np.ndarray, mocap_pos: np.ndarray) -> None:
    scene.data.qpos[:] = qpos
    scene.data.mocap_pos[:] = mocap_pos
    # Kinematics places bodies; camlight places cameras and lights (without it the frame is
    # black). Velocities, forces and the rest of mj_forward do not change the picture.
    mujoco.mj_kinematics(scene.model, scene.data)
    mujoco.mj_camlight(scene.model, scene.data)


def _draw(
    key: tuple[str, int, int], camera: int, qpos: np.ndarray, mocap_pos: np.ndarray
) -> np.ndarray:
    """Runs on a render thread: one frame per row of qpos [N, nq] / mocap_pos [N, nmocap, 3]."""
    scene = _SCENES[(_here(), key)]
    _, height, width = key
    out = np.empty((qpos.shape[0], height, width, 3), np.uint8)
    for i in range(qpos.shape[0]):
        _pose(scene, qpos[i], mocap_pos[i])
        scene.renderer.update_scene(scene.data, camera=camera)
        scene.renderer.render(out=out[i])
    return out


def _grid(n: int, height: int, width: int, max_side: int) -> tuple[int, int]:
    """(rows, cols) of one pass's tiles for n >= 1 worlds: near-square, within max_side a side
    (one tile at least, whatever its size). A pass takes rows * cols worlds."""
    cap_cols, cap_rows = max(1, max_side // width), max(1, max_side // height)
    m = min(n, cap_cols * cap_rows)
    cols = min(cap_cols, math.ceil(math.sqrt(m)))
    rows = math.ceil(m / cols)
    if rows > cap_rows:
        rows = cap_rows
        cols = math.ceil(m / rows)
    return rows, cols


def _make_con(scene: _Scene, off_width: int, off_height: int) -> mujoco.MjrContext:
    """An MjrContext (GL context current) whose offscreen buffer is off_width x off_height."""
    model = copy.deepcopy(scene.model)  # only the buffer size differs; drawing uses scene.model
    model.vis.global_.offwidth = off_width
    model.vis.global_.offheight = off_height
    con = mujoco.MjrContext(model, FONT_SCALE)
    mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, con)
    return con


def _open_tiler(scene: _Scene, key: tuple[str, int, int], mode: str) -> _Tiler:
    """Runs on the render thread: create (once) the tiling context of `mode` for `key`."""
    if mode not in scene.tilers:
        from OpenGL import GL  # PyOpenGL (a mujoco dependency); imported once EGL is chosen

        _, height, width = key
        gl = mujoco.GLContext(width, height)
        gl.make_current()
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        scene.tilers[mode] = _Tiler(
            mode=mode,
            gl=gl,
            # "tiled" draws at the origin of a buffer of the image's size, as mujoco.Renderer
            # does (its buffer is larger, which changes nothing inside the viewport).
            con=_make_con(scene, width, height),
            scn=mujoco.MjvScene(scene.model, maxgeom=MAX_GEOM),
            opt=mujoco.MjvOption(),
            cam=cam,
            gl_max_side=int(GL.glGetIntegerv(GL.GL_MAX_RENDERBUFFER_SIZE)),
        )
    return scene.tilers[mode]


def _ensure_atlas(scene: _Scene, tiler: _Tiler, width: int, height: int) -> None:
    """Grow (never shrink) the tile framebuffer to at least width x height. GL context current."""
    if width <= tiler.atlas[0] and height <= tiler.atlas[1]:
        return
    width, height = max(width, tiler.atlas[0]), max(height, tiler.atlas[1])
    if tiler.mode == "tiled":
        # Aux buffer 0 is the atlas: single-sampled (tiles arrive resolved), color only.
        mujoco.mjr_addAux(0, width, height, 0, tiler.con)
    else:
        # "viewport" draws into the offscreen buffer itself, which only a new context resizes
        # with the same formats (mjr_resizeOffscreen hard-codes its depth format).
        tiler.con.free()
        tiler.con = _make_con(scene, width, height)
    tiler.atlas = (width, height)


def _draw_tiled(
    key: tuple[str, int, int], camera: int, qpos: np.ndarray, mocap_pos: np.ndarray, mode: str
) -> np.ndarray:
    """Runs on a render thread: like `_draw`, through one framebuffer of tiles ("tiled" or
    "viewport", see the module docstring) read back once per pass."""
    from OpenGL import GL

    scene = _SCENES[(_here(), key)]
    _, height, width = key
    n = qpos.shape[0]
    out = np.empty((n, height, width, 3), np.uint8)
    tiler = _open_tiler(scene, key, mode)
    tiler.gl.make_current()
    rows, cols = _grid(n, height, width, min(MAX_ATLAS_SIDE, tiler.gl_max_side))
    _ensure_atlas(scene, tiler, cols * width, rows * height)
    con, scn, cam = tiler.con, tiler.scn, tiler.cam
    cam.fixedcamid = camera
    origin = mujoco.MjrRect(0, 0, width, height)
    per_pass = rows * cols
    for start in range(0, n, per_pass):
        k = min(per_pass, n - start)
        used_rows = math.ceil(k / cols)
        for i in range(k):
            _pose(scene, qpos[start + i], mocap_pos[start + i])
            mujoco.mjv_updateScene(
                scene.model, scene.data, tiler.opt, None, cam, mujoco.mjtCatBit.mjCAT_ALL, scn
            )
            # Tile (r, c) counted from the top left; GL's rows count from the bottom.
            r, c = divmod(i, cols)
            left, bottom = c * width, (used_rows - 1 - r) * height
            if mode == "viewport":
                mujoco.mjr_render(mujoco.MjrRect(left, bottom, width, height), scn, con)
                continue
            mujoco.mjr_render(origin, scn, con)
            # The resolve mjr_readPixels does (same rectangle, GL_NEAREST), then a plain copy of
            # the resolved pixels into the tile: bit-identical to a "frame" readback.
            src = con.offFBO
            if con.offSamples:
                GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, con.offFBO)
                GL.glBindFramebuffer(GL.GL_DRAW_FRAMEBUFFER, con.offFBO_r)
                GL.glBlitFramebuffer(
                    0, 0, width, height, 0, 0, width, height, GL.GL_COLOR_BUFFER_BIT, GL.GL_NEAREST
                )
                src = con.offFBO_r
            GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, src)
            GL.glBindFramebuffer(GL.GL_DRAW_FRAMEBUFFER, con.auxFBO[0])
            GL.glBlitFramebuffer(
                0,
                0,
                width,
                height,
                left,
                bottom,
                left + width,
                bottom + height,
                GL.GL_COLOR_BUFFER_BIT,
                GL.GL_NEAREST,
            )
            mujoco.mjr_restoreBuffer(con)  # mjr_render draws into whatever is bound
        raw = np.empty((used_rows * height, cols * width, 3), np.uint8)
        if mode == "viewport":
            mujoco.mjr_readPixels(
                raw, None, mujoco.MjrRect(0, 0, cols * width, used_rows * height), con
            )
        else:
            GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, con.auxFBO[0])
            GL.glReadBuffer(GL.GL_COLOR_ATTACHMENT0)
            GL.glPixelStorei(GL.GL_PACK_ALIGNMENT, 1)
            GL.glReadPixels(
                0, 0, cols * width, used_rows * height, GL.GL_RGB, GL.GL_UNSIGNED_BYTE, raw
            )
            mujoco.mjr_restoreBuffer(con)
        # Rows come bottom-up: flip, then cut the tiles out in row-major order.
        tiles = raw[::-1].reshape(used_rows, height, cols, width, 3).swapaxes(1, 2)
        out[start : start + k] = tiles.reshape(-1, height, width, 3)[:k]
    return out


def _close_all() -> None:
    """Runs on a render thread: free its GL contexts where they are current."""
    mine = [where for where in _SCENES if where[0] == _here()]
    for where in mine:
        scene = _SCENES.pop(where)
        scene.renderer.close()
        for tiler in scene.tilers.values():
            tiler.gl.make_current()
            tiler.con.free()
            tiler.gl.free()
        scene.tilers.clear()


def _shutdown() -> None:
    busy = {index for index, _ in _SCENES}
    for job in [_WORKERS[index].submit(_close_all) for index in sorted(busy)]:
        job.result(timeout=30)


# `atexit` handlers run after concurrent.futures has stopped accepting work, too late to reach the
# render thread; threading's exit hooks run before, in reverse order of registration, so this one
# runs while the executor (registered when concurrent.futures.thread was imported) still works.
# Without it, Renderer.__del__ runs during interpreter teardown and prints a TypeError.
threading._register_atexit(_shutdown)


def camera_id(mj_model: mujoco.MjModel, camera: str | int) -> int:
    """The id of a camera given by name or id; ValueError for one the model lacks."""
    if isinstance(camera, str):
        cam_id = mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        if cam_id < 0:
            raise ValueError(f"the model has no camera named {camera!r}")
        return cam_id
    cam_id = int(camera)
    if not 0 <= cam_id < mj_model.ncam:
        raise ValueError(f"camera id {cam_id} out of range [0, {mj_model.ncam})")
    return cam_id


class Renderer:
    """Renders the observation s_t (an RGB image) of one world from its positions.

    One object per (model, camera, image size, quality). The object holds no GL state itself; the
    GL renderers it draws with live on the render thread, shared by every equal model and size.
    `draw` (settable) picks how a batch of more than one world is drawn; see the module docstring.
    """

    def __init__(
        self,
        mj_model: mujoco.MjModel,
        height: int = 84,
        width: int = 84,
        camera: str | int = 0,
        quality: str = "fast",
        timeout_s: float = 120.0,
        draw: str = "tiled",
        threads: int = 1,
    ) -> None:
        """Build the renderer and draw one test frame, so a broken EGL setup fails here.

        Args:
          mj_model: the model to draw; copied, never modified.
          height, width: image size in pixels.
          camera: name or id of a camera of the model.
          quality: "fast" (no shadow map: ~10x cheaper under Mesa's CPU rasterizer) or "high".
          timeout_s: how long construction waits for EGL before it gives up.
          draw: "tiled" (one readback per batch, the same pixels as "frame"), "frame" (one
            mujoco.Renderer frame after another) or "viewport" (tiles drawn in place; a few edge
            pixels differ from "frame"). Batches of one world are always drawn "frame".
          threads: render threads a batch is shared among (each its own contiguous part of the
            worlds, drawn as `draw` says); the pixels are the same for every count.

        Raises:
          ValueError: unknown quality, draw mode or camera, or threads < 1.
          RuntimeError: EGL cannot be initialised (the message says what to install).
        """
        if quality not in QUALITIES:
            raise ValueError(f"render quality must be one of {QUALITIES}, got {quality!r}")
        if draw not in DRAW_MODES:
            raise ValueError(f"draw must be one of {DRAW_MODES}, got {draw!r}")
        if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
            raise ValueError(f"threads must be an int >= 1, got {threads!r}")
        cam_id = camera_id(mj_model, camera)

        model = copy.deepcopy(mj_model)
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, height)
        if quality == "fast":
            model.vis.quality.shadowsize = 0
            model.light_castshadow[:] = 0

        self.height, self.width, self.camera, self.draw = height, width, cam_id, draw
        self.threads = threads
        self._model = model  # what another render thread opens its own scene of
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
        every world of the batch (as `self.draw` says). `render` is its traceable face.
        """
        qpos = np.asarray(qpos)
        batch = qpos.shape[:-1]
        n = int(np.prod(batch))
        q = qpos.reshape(n, self._nq)
        # broadcast_all gives mocap_pos the same batch dims; broadcast_to also covers direct calls.
        m = np.broadcast_to(np.asarray(mocap_pos), (*batch, self._nmocap, 3)).reshape(
            n, self._nmocap, 3
        )
        if self.draw not in DRAW_MODES:
            raise ValueError(f"draw must be one of {DRAW_MODES}, got {self.draw!r}")
        parts = np.array_split(np.arange(n), max(1, min(self.threads, n)))
        jobs = [_worker(j).submit(self._draw_part, q[p], m[p]) for j, p in enumerate(parts)]
        frames = np.concatenate([job.result() for job in jobs])
        return frames.reshape(*batch, self.height, self.width, 3)

    def _draw_part(self, qpos: np.ndarray, mocap_pos: np.ndarray) -> np.ndarray:
        """Runs on a render thread: its part of a batch, in its own scene (opened on first use)."""
        _open_scene(self._key, self._model)
        if qpos.shape[0] > 1 and self.draw != "frame":
            return _draw_tiled(self._key, self.camera, qpos, mocap_pos, self.draw)
        return _draw(self._key, self.camera, qpos, mocap_pos)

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
