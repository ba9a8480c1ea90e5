"""Vision-based random target reaching (Hafez et al., "Curious Meta-Controller", Sec. V-A).

A planar 3-DoF arm with a two-finger gripper on a table reaches a red cylinder seen from a ceiling
camera (84x84 RGB, the observation s_t). Model: `assets/mjcf/reach.xml`.

Task:
  action a_t in [-1, 1]^3 (clipped), scaled by `max_step_deg` (20 degrees) and added to the joint
  position targets u_t, which are clipped to the joint range [-pi/2, pi/2]: u_{t+1} = clip(u_t +
  a_t * max_step). The joints themselves are unlimited, so the clip is what enforces the range.
  Success: ||c^t - c^g|| < zone radius = 0.1 * arm length L (c^t the target's centre, c^g the
  gripper's centre; both lie in the arm's plane at the same height, so the planar xy distance is
  the Euclidean distance). Dense reward r^ext_t = +1 on success, else -||c^t - c^g|| (metres);
  sparse reward 1 on success, else 0. done = 1 on success or after `episode_length` steps (then
  info["truncation"] = 1).

Physics (chosen for MJX speed, BENCHMARKS.md: solver iterations dominate the cost):
  no contacts and no constraints; Euler integrator, timestep dt = 0.02 s, N_SUBSTEPS = 5 per env
  step (0.1 s). The joints carry armature I = 1; the gram-weight links add at most 0.7% to the
  joint-space inertia, so each joint is decoupled: I q'' = kp (u - q) - d q' with kp = 4 I / dt^2
  and damping d = 8 I / dt, damping integrated implicitly. Per substep the error e = q - u and
  w = dt q' follow w' = (w - 4 e) / 9, e' = e + w', a double pole at 1/3: after 5 substeps a
  20-degree step is left with 0.36 degrees of error (tests/test_reach.py checks < 1 degree).

Target: a mocap body, so its position is `data.mocap_pos` (no DoF to integrate) and reaches the
renderer beside qpos. Each reset places it uniformly (in area) in the reachable region: rejection
sampling in the box base +- L with `N_TARGET_TRIES` candidates, tested by `is_reachable`.

Observation "state" (float32 [10]): joint angles q (3, rad), joint targets u (3, rad), target
centre c^t xy (2, m), gripper centre c^g xy (2, m).

The positions used for reward and observation come from qpos through `forward_kinematics`; the
derived fields of `data` (xpos, site_xpos) are those at the start of the last substep, as after any
`mj_step`.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from cmc_jax import tasks
from cmc_jax.envs.base import Env, State, mjcf_path

XML_PATH = mjcf_path("reach.xml")

N_SUBSTEPS = 5
"""Physics steps per env step: enough for a 20-degree target step to settle within 0.4 degrees."""
N_TARGET_TRIES = 64
"""Rejection-sampling candidates per reset; the box accepts ~36%, so all fail with p ~ 1e-13."""
N_BASE_ANGLES = 721
"""Base-joint angles (0.25 degree apart) that `is_reachable` tries as witnesses."""
JOINT_LIMIT = math.pi / 2
"""Range of every joint, +- pi/2 (Sec. V-A)."""
ZONE_FRACTION = 0.1
"""Target zone radius as a fraction of the arm's total length (Sec. V-A)."""
HOME_POSE = (-math.pi / 4, math.pi / 2, math.pi / 2)
"""Joint angles at every reset: folded, with the gripper near the reachable region's centroid."""

JOINTS = ("j1", "j2", "j3")
CAMERA = "ceiling"
IMAGE_HEIGHT, IMAGE_WIDTH = tasks.spec("reach").image_shape
"""The paper's 84x84 camera image, as registered."""


def forward_kinematics(q: jax.Array, link_lengths: jax.Array, base_xy: jax.Array) -> jax.Array:
    """Gripper centre c^g (xy) of the planar arm: q [..., 3] -> [..., 2]."""
    phi = jnp.cumsum(q, axis=-1)
    return base_xy + jnp.stack(
        [(link_lengths * jnp.cos(phi)).sum(-1), (link_lengths * jnp.sin(phi)).sum(-1)], axis=-1
    )


def is_reachable(
    p: jax.Array, link_lengths: jax.Array, base_xy: jax.Array, n_base_angles: int = N_BASE_ANGLES
) -> jax.Array:
    """Whether the gripper centre can be at p [..., 2] with every joint in [-pi/2, pi/2].

    For each of `n_base_angles` base angles q1 the rest is a 2-link arm (l2, l3), whose reachable
    set is known in closed form: radius rho in [sqrt(l2^2 + l3^2), l2 + l3] (|q3| <= pi/2) and
    polar angle within +-(pi/2 + beta(rho)), beta the angle the last link adds. A True is exact
    (a witness exists); points within ~L * 0.2 degrees of the boundary may read False.
    """
    l1, l2, l3 = link_lengths[0], link_lengths[1], link_lengths[2]
    q1 = jnp.linspace(-JOINT_LIMIT, JOINT_LIMIT, n_base_angles)
    d = (p - base_xy)[..., None, :]
    # p in the frame of link 2's joint, for every q1.
    x = d[..., 0] * jnp.cos(q1) + d[..., 1] * jnp.sin(q1) - l1
    y = -d[..., 0] * jnp.sin(q1) + d[..., 1] * jnp.cos(q1)
    rho2 = x**2 + y**2
    cos_q3 = (rho2 - l2**2 - l3**2) / (2 * l2 * l3)
    c3 = jnp.clip(cos_q3, 0.0, 1.0)
    beta = jnp.arctan2(l3 * jnp.sqrt(1.0 - c3**2), l2 + l3 * c3)
    ok = (cos_q3 >= 0.0) & (cos_q3 <= 1.0) & (jnp.abs(jnp.arctan2(y, x)) <= JOINT_LIMIT + beta)
    return ok.any(axis=-1)


def sample_reachable(
    rng: jax.Array, link_lengths: jax.Array, base_xy: jax.Array, n_tries: int = N_TARGET_TRIES
) -> jax.Array:
    """A point [2] uniform in area over the reachable region (rejection sampling in base +- L).

    The first accepted candidate of i.i.d. uniform ones is uniform over the accepted set. If none
    is accepted, forward kinematics of uniform joint angles gives a reachable (non-uniform) point.
    """
    k_box, k_joint = jax.random.split(rng)
    arm = link_lengths.sum()
    cand = base_xy + jax.random.uniform(k_box, (n_tries, 2), minval=-arm, maxval=arm)
    ok = is_reachable(cand, link_lengths, base_xy)
    q = jax.random.uniform(k_joint, (3,), minval=-JOINT_LIMIT, maxval=JOINT_LIMIT)
    fallback = forward_kinematics(q, link_lengths, base_xy)
    return jnp.where(ok.any(), cand[jnp.argmax(ok)], fallback)


class ReachEnv(Env):
    """Random target reaching with a 3-DoF arm (Sec. V-A). See the module docstring."""

    def __init__(
        self,
        reward: str = "sparse",
        pixels: bool = True,
        episode_length: int = 50,
        max_step_deg: float = 20.0,
        render_quality: str = "fast",
        render_threads: int = 1,
        renderer: str = "gl",
        home_pose: tuple[float, float, float] = HOME_POSE,
        image_height: int = IMAGE_HEIGHT,
        image_width: int = IMAGE_WIDTH,
    ) -> None:
        """
        Args:
          reward: "sparse" (1 on success else 0) or "dense" (+1 on success else -||c^t - c^g||).
          pixels: render s_t into obs["pixels/view_0"]; False builds no renderer at all.
          episode_length: T, steps before done with truncation.
          max_step_deg: the largest joint-target change per step, in degrees, for |a| = 1.
          render_quality: "fast" (no shadows) or "high" (shadow map).
          render_threads: host threads that draw a batch of worlds (same frames for any count).
          renderer: "gl" (OpenGL on the host) or "warp" (MuJoCo Warp's ray tracer on the
            device, no host round trip; needs warp-lang): config.RENDERERS.
          home_pose: joint angles (rad) at every reset, each within [-pi/2, pi/2].
          image_height, image_width: camera image size (the paper: 84x84).
        """
        self._init_common(reward, episode_length, max_step_deg)
        if len(home_pose) != 3 or any(abs(a) > JOINT_LIMIT for a in home_pose):
            raise ValueError(f"home_pose must be 3 angles in [-pi/2, pi/2], got {home_pose}")

        self._mj_model = mujoco.MjModel.from_xml_path(str(XML_PATH))
        m = self._mj_model
        self._mjx_model = mjx.put_model(m, impl="jax")
        self._dt = float(m.opt.timestep) * N_SUBSTEPS

        def obj_id(kind: mujoco.mjtObj, name: str) -> int:
            i = mujoco.mj_name2id(m, kind, name)
            if i < 0:
                raise ValueError(f"{XML_PATH.name} has no {kind.name} named {name!r}")
            return i

        joint_ids = [obj_id(mujoco.mjtObj.mjOBJ_JOINT, n) for n in JOINTS]
        self._qadr = jnp.asarray(m.jnt_qposadr[joint_ids])
        # The actuators must drive j1..j3 in that order for ctrl to be the joint targets u.
        if list(m.actuator_trnid[:, 0]) != joint_ids:
            raise ValueError(f"{XML_PATH.name}: actuators must drive {JOINTS} in order")
        link = [obj_id(mujoco.mjtObj.mjOBJ_BODY, f"link{i}") for i in (1, 2, 3)]
        grip = obj_id(mujoco.mjtObj.mjOBJ_SITE, "gripper")
        self._mocap = int(m.body_mocapid[obj_id(mujoco.mjtObj.mjOBJ_BODY, "target")])
        lengths = (m.body_pos[link[1], 0], m.body_pos[link[2], 0], m.site_pos[grip, 0])
        self._link_lengths = jnp.asarray(lengths, jnp.float32)
        self._base_xy = jnp.asarray(m.body_pos[link[0], :2], jnp.float32)
        # The target's centre sits at the gripper's height: the planar distance is the distance.
        self._plane_z = float(m.body_pos[link[0], 2])
        self._home = jnp.asarray(home_pose, jnp.float32)
        self._data0 = mjx.make_data(self._mjx_model)

        self._init_renderer(
            pixels, image_height, image_width, CAMERA, render_quality, render_threads, renderer
        )

    @property
    def action_size(self) -> int:
        return self._mj_model.nu

    @property
    def dt(self) -> float:
        """Seconds of simulated time per env step (timestep x N_SUBSTEPS)."""
        return self._dt

    @property
    def link_lengths(self) -> np.ndarray:
        """(l1, l2, l3) in metres; l3 ends at the gripper centre c^g."""
        return np.asarray(self._link_lengths)

    @property
    def arm_length(self) -> float:
        """L, the arm's total length (base joint to gripper centre, stretched)."""
        return float(self.link_lengths.sum())

    @property
    def zone_radius(self) -> float:
        """Radius of the target zone around c^t: 0.1 L (Sec. V-A)."""
        return ZONE_FRACTION * self.arm_length

    def reset(self, rng: jax.Array) -> State:
        target = sample_reachable(rng, self._link_lengths, self._base_xy)
        mocap = (
            jnp.zeros((self._mj_model.nmocap, 3))
            .at[self._mocap]
            .set(jnp.append(target, self._plane_z))
        )
        data = self._data0.replace(
            qpos=self._data0.qpos.at[self._qadr].set(self._home),
            ctrl=self._home,
            mocap_pos=mocap,
        )
        # Positions are all a reset needs (mjx.step recomputes the rest); mjx.forward would cost
        # three times the compile time.
        data = mjx.kinematics(self._mjx_model, data)
        obs, metrics = self._observe(data)
        zero = jnp.zeros((), jnp.float32)
        return State(data, obs, zero, zero, metrics, {"truncation": zero})

    def step(self, state: State, action: jax.Array) -> State:
        action = jnp.clip(action, -1.0, 1.0)
        ctrl = jnp.clip(state.data.ctrl + action * self._max_step, -JOINT_LIMIT, JOINT_LIMIT)
        data = state.data.replace(ctrl=ctrl)

        def substep(d, _):
            return mjx.step(self._mjx_model, d), None

        data, _ = jax.lax.scan(substep, data, None, length=N_SUBSTEPS)
        obs, metrics = self._observe(data)
        success = metrics["success"] > 0
        steps = jnp.round(data.time / self._dt).astype(jnp.int32)
        timeout = steps >= self._episode_length
        done = (success | timeout).astype(jnp.float32)
        truncation = (timeout & ~success).astype(jnp.float32)
        reward = metrics[f"reward/{self._reward_kind}"]
        return state.replace(
            data=data,
            obs=obs,
            reward=reward,
            done=done,
            # Keys a wrapper added (Brax's EvalWrapper adds "reward") must survive: wrappers carry
            # the state through lax.scan, whose carry keeps one pytree structure.
            metrics={**state.metrics, **metrics},
            info={**state.info, "truncation": truncation},
        )

    def _observe(self, data: mjx.Data) -> tuple[dict[str, jax.Array], dict[str, jax.Array]]:
        q = data.qpos[self._qadr]
        gripper = forward_kinematics(q, self._link_lengths, self._base_xy)
        target = data.mocap_pos[self._mocap, :2]
        distance = jnp.linalg.norm(target - gripper)
        success = distance < self.zone_radius
        metrics = {
            "success": success.astype(jnp.float32),
            "distance": distance,
            "reward/dense": jnp.where(success, 1.0, -distance).astype(jnp.float32),
            "reward/sparse": success.astype(jnp.float32),
        }
        obs = {"state": jnp.concatenate([q, data.ctrl, target, gripper]).astype(jnp.float32)}
        if self._renderer is not None:
            obs["pixels/view_0"] = self._renderer.render(data.qpos, data.mocap_pos)
        return obs, metrics
