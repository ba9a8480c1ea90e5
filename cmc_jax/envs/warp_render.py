"""s_t drawn on the device: MuJoCo Warp's batch ray tracer (MJX's `render`), no host round trip.

`Renderer` (render.py) draws with OpenGL on the host: every step the device sends the worlds'
poses to the host, waits while the render thread draws them one after another, and gets the
frames back. On an H200 that is 5.07 of the 8.48 ms of 20 reach runs' acting step, ~1.5 ms of
it the round trip itself (BENCHMARKS.md, 2026-12-23). `WarpRenderer` has the same face
(`render(qpos, mocap_pos)`, traceable, any number of vmaps) and draws every world of the batch in
two of MuJoCo Warp's kernels launched from XLA (refit the scene's bounding-volume hierarchy, then
cast one ray a pixel), so the frames never leave the device.

Not the same pixels as OpenGL: a ray tracer shades each pixel at one sample where OpenGL
multisamples (edges are hard), and its lighting model is MuJoCo Warp's, close to but not
MuJoCo's fixed pipeline; tests/test_warp_render.py bounds the difference on reach and grasp
(a few percent of pixels, at the edges). An agent trained on one renderer sees slightly other
frames on the other, so `env.renderer` is part of a run's config, and "gl" stays the default
(bit-identical to `mujoco.Renderer`).

The poses: qpos and mocap_pos give the bodies through MJX's own kinematics (its JAX
implementation, as `mj_kinematics` would on the host), cameras through `camlight`; lights,
which MJX's JAX implementation does not place, from their bodies' frames here (fixed lights
only: the two tasks' are). MuJoCo Warp's render context is made for a fixed number of worlds, so
a context is made for each batch size the first time a trace asks for it (under nested vmaps
also one for each inner size, which JAX traces once for the output's shape: small buffers).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from cmc_jax.envs.render import QUALITIES, camera_id


def import_warp(what: str):
    """warp-lang, told to print warnings and errors only (at its default, info, it prints a
    line for every kernel module it loads); ImportError naming `what` needs it if it is absent."""
    try:
        import warp
    except ImportError as e:  # the ecosystem extra brings it (pip install -e '.[ecosystem]')
        raise ImportError(
            f"{what} needs warp-lang (the ecosystem extra: pip install -e '.[ecosystem]'), "
            "which this environment lacks"
        ) from e
    warp.config.log_level = max(warp.config.log_level, warp.LOG_WARNING)
    return warp


class WarpRenderer:
    """Frames of one camera, height x width RGB uint8, drawn by MuJoCo Warp on the device."""

    def __init__(
        self,
        mj_model: mujoco.MjModel,
        height: int,
        width: int,
        camera: str | int = 0,
        quality: str = "high",
    ):
        """Args:
          mj_model: the task's model (not modified).
          height, width: frame size in pixels.
          camera: camera name or id.
          quality: "high" casts the lights' shadows (those with castshadow), "fast" none, as
            the GL renderer's qualities do.

        Raises:
          ImportError: warp-lang is not installed.
          ValueError: an unknown camera or quality, or a light that is not fixed to its body.
        """
        if quality not in QUALITIES:
            raise ValueError(f"render quality must be one of {QUALITIES}, got {quality!r}")
        cam = camera_id(mj_model, camera)
        moving = [i for i in range(mj_model.nlight) if mj_model.light_mode[i] != 0]
        if moving:
            names = [mujoco.mj_id2name(mj_model, mujoco.mjtObj.mjOBJ_LIGHT, i) for i in moving]
            raise ValueError(
                f"renderer 'warp' places fixed lights only; lights {names} track a body "
                "(mode other than 'fixed'): use renderer 'gl'"
            )
        import_warp("env.renderer 'warp' (use 'gl' without it)")
        self.height, self.width, self.camera = int(height), int(width), cam
        self._model = mj_model
        self._nq, self._nmocap = mj_model.nq, mj_model.nmocap
        self._shadows = quality == "high" and bool(np.any(mj_model.light_castshadow))
        self._jax_model = mjx.put_model(mj_model, impl="jax")
        self._warp_model = mjx.put_model(mj_model, impl="warp")
        self._contexts: dict[int, object] = {}  # worlds -> MJX RenderContext (kept alive here)

        @jax.custom_batching.custom_vmap
        def draw(qpos, mocap_pos):
            return self._draw(qpos, mocap_pos)

        @draw.def_vmap
        def draw_batched(axis_size, in_batched, qpos, mocap_pos):
            # The batch axis is leading; an unbatched input is the same for every world. Calling
            # `draw` again hands an enclosing vmap's axis to this rule in turn, so _draw sees
            # every world of every vmap at once, as one call of the ray tracer.
            qpos, mocap_pos = (
                x if b else jnp.broadcast_to(x, (axis_size, *x.shape))
                for x, b in zip((qpos, mocap_pos), in_batched, strict=True)
            )
            return draw(qpos, mocap_pos), True

        self._draw_any = draw

    def context(self, worlds: int):
        """MuJoCo Warp's render context for a batch of `worlds` (made on first use)."""
        if worlds not in self._contexts:
            self._contexts[worlds] = mjx.create_render_context(
                mjm=self._model,
                nworld=worlds,
                cam_res=(self.width, self.height),
                render_rgb=True,
                render_depth=False,
                cam_active=[self.camera],
                use_shadows=self._shadows,
            )
        return self._contexts[worlds]

    def _poses(self, qpos: jax.Array, mocap_pos: jax.Array):
        """One world's bodies, camera and lights: (geom_xpos, geom_xmat, cam_xpos, cam_xmat,
        light_xpos, light_xdir)."""
        m = self._model
        d = mjx.make_data(self._jax_model).replace(qpos=qpos, mocap_pos=mocap_pos)
        d = mjx.camlight(self._jax_model, mjx.kinematics(self._jax_model, d))
        body = jnp.asarray(m.light_bodyid)
        rot = d.xmat[body]  # [nlight, 3, 3]
        light_xpos = d.xpos[body] + jnp.einsum("lij,lj->li", rot, jnp.asarray(m.light_pos))
        light_xdir = jnp.einsum("lij,lj->li", rot, jnp.asarray(m.light_dir))
        return d.geom_xpos, d.geom_xmat, d.cam_xpos, d.cam_xmat, light_xpos, light_xdir

    def _draw(self, qpos: jax.Array, mocap_pos: jax.Array) -> jax.Array:
        """qpos [..., nq], mocap_pos [..., nmocap, 3] -> uint8 [..., H, W, 3], outside any vmap."""
        batch = qpos.shape[:-1]
        n = math.prod(batch)
        q = qpos.reshape(n, self._nq)
        mp = jnp.broadcast_to(mocap_pos, (*batch, self._nmocap, 3)).reshape(n, self._nmocap, 3)
        gx, gm, cx, cm, lx, ld = jax.vmap(self._poses)(q, mp)
        data = jax.vmap(lambda _: mjx.make_data(self._model, impl="warp"))(jnp.arange(n))
        data = data.replace(geom_xpos=gx, geom_xmat=gm, cam_xpos=cx, cam_xmat=cm)
        data = data.tree_replace({"_impl.light_xpos": lx, "_impl.light_xdir": ld})
        ctx = self.context(n)
        data = mjx.refit_bvh(self._warp_model, data, ctx.pytree())
        packed, _, _ = mjx.render(self._warp_model, data, ctx.pytree())
        start = int(ctx.rgb_adr.numpy()[self.camera])
        packed = packed[:, start : start + self.height * self.width]  # 0x00RRGGBB per pixel
        channels = [(packed >> s) & 0xFF for s in (16, 8, 0)]
        frames = jnp.stack(channels, axis=-1).astype(jnp.uint8)
        return frames.reshape(*batch, self.height, self.width, 3)

    def render(self, qpos: jax.Array, mocap_pos: jax.Array) -> jax.Array:
        """s_t of one world: qpos [nq], mocap_pos [nmocap, 3] (may be [0, 3]) -> uint8 [H, W, 3].

        Traceable, under jit and any number of vmaps (all of whose worlds one call draws)."""
        qpos = jnp.asarray(qpos).reshape(self._nq)
        mocap_pos = jnp.asarray(mocap_pos, jnp.float32).reshape(self._nmocap, 3)
        return self._draw_any(qpos, mocap_pos)
