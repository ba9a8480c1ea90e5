"""Vision-based grasping (Hafez et al., "Curious Meta-Controller", Sec. V-B), simulated with MJX.

A seated child-sized humanoid (`assets/mjcf/grasp.xml`) sweeps its right hand over a
table with one shoulder hinge and closes two index fingers and a thumb around a red glass, seen in
64x32 RGB images (obs["pixels/view_0"], uint8 [32, 64, 3]) from behind and above its head.

Task:
  action[0] in [-1, 1]: shoulder target u_{t+1} = clip(u_t + action[0] * max_step, +-100 deg).
  action[1] in [-1, 1]: > 0 closes the hand, <= 0 opens it. The three finger hinges are coupled:
    one command sets the same target on their three position actuators, open -30 deg or closed
    +40 deg (a sub-range of the paper's +-160 deg: beyond -30 the fingers only swing further from
    the glass, and the glass stops a closing finger at ~10-16 deg, so +40 squeezes it).
  Success check (the paper's): after an action with the hand closed, the shoulder moves
    CHECK_DEG = 20 deg opposite to its last movement with the hand still closed, physics runs, and
    ||c^t - c^h|| (glass centre to hand centre) is measured: below 0.04 m, with the glass upright,
    is a success. Otherwise the hand opens and the shoulder returns to u_{t+1}, simulated too.
  Toppled: the glass axis tilts more than 45 deg, or the glass centre leaves the table top.
  Rewards: dense +1 success, -1 toppled, else -||c^t - c^h|| (metres, after the step); sparse +1,
    -1, else 0. metrics["reward/dense"] and metrics["reward/sparse"] hold both, as in reach.
  done = 1 on success, topple, or after T = episode_length steps (then info["truncation"] = 1).
  Reset: shoulder at START_DEG = -70 deg, hand open, the glass upright on the hand's arc where the
    hand centre is at a shoulder angle uniform in GOAL_RANGE_DEG = [-40, 30] deg: always ahead of
    the open palm, hence reachable and graspable (`grasp_angle` inverts this for scripted policies).

State that must survive an auto-reset lives in `data` (Brax's AutoResetWrapper swaps data and obs
only): the targets are data.ctrl, and data.userdata = (steps taken, sign of the last shoulder move,
+1 before the first move: the way the hand approaches the glass).

Observation "state" (float32 [13]): shoulder angle, shoulder target (rad); hand command (1 closed,
0 open); finger angles index1, index2, thumb (rad); c^t - c^h (3, m); c^t (3, m, world); cos of
the glass's tilt. metrics: "success", "toppled", "distance" (||c^t - c^h|| after the step),
"grasped" (the hand closed with c^t within 0.04 m of c^h before the check), "reward/dense",
"reward/sparse".

Physics: timestep 10 ms; each phase (act, check, release) is `substeps` physics steps. The check
and release phases sit in `lax.cond`s inside one `lax.scan` over the phases, so that mjx.step is
traced and compiled once (with three separately traced phases, the first version compiled in
85 s; this one in 20 s). Contacts: only 8 explicit pairs (7 hand capsules against the glass's
capsule, the glass's cylinder against the table plane), all closed-form in MJX; pyramidal cones,
Newton solver. impl="mujoco" steps the same model in MuJoCo's C library on the host instead
(_HostPhases: one pure_callback a step, each world only the phases it needs).

Measured on the 2-core CPU, shared with other jobs (load average 3-4, so +-30%); a scripted policy
moves the target to `grasp_angle` then closes. Solver settings, at batch 32 (32 resets, 8 steps of
jit(vmap(scan)), pixels off; ms per world-step, 3 phases each under vmap):

  iterations ls_iterations substeps | success toppled | ms/step/world
      1           1           10     |  0.03    0.53   |   0.51  (the glass explodes: NaNs)
      2           2           10     |  0.94    0.06   |   0.99
      3           3           10     |  1.00    0.00   |   1.22
      4           2           10     |  1.00    0.00   |   0.85  <- default
      4           4           10     |  1.00    0.00   |   1.02
      8           8           10     |  1.00    0.00   |   1.62
      2           2           20     |  0.66    0.34   |   1.48
      4           4           20     |  1.00    0.00   |   2.16
The solver stops early once converged, so iterations is a cap and cost grows less than linearly.
Shorter phases and longer physics steps (2026-12-18, same machine busier; 32 scripted resets,
then 64 worlds of uniform random actions for 50 steps: `python -m experiments.grasp_physics`):

  timestep substeps it/ls | scripted success toppled | random success toppled NaN worlds
   10 ms      10     4/2  |      32/32        0      |     0.125   0.484    0   <- default
   10 ms      10     4/1  |      32/32        0      |     0.156   0.438    0
   10 ms       8     4/2  |      32/32        0      |     0.109   0.531    0
   10 ms       7     4/2  |      32/32        0      |     0.109   0.531    1
   10 ms       8     4/1  |      30/32        2      |     0.125   0.516    0
   10 ms      10     3/1  |      32/32        0      |     0.109   0.516    5
   10 ms       5     4/2  |      28/32        4      |     0.109   0.531    0
   20 ms       5     4/2  |       0/32       32      |     0.188   0.453    6
   25 ms       4     4/2  |       0/32       32      |     0.062   0.578   15
   33 ms       3     4/2  |       0/32       32      |     0.078   0.562   18
   50 ms       2     4/2  |       0/32       31      |     0.109   0.516   23
  impl="warp" (defaults)  |      32/32        0      |     0.156   0.453    0
  impl="mujoco" (defaults)|      32/32        0      |     0.141   0.484    3
(impl="mujoco", 2026-12-25: MuJoCo's C physics on the host, in mujoco.rollout; its NaN worlds
are the ones MuJoCo found unstable, each after its done, as MJX's: of 512 more random worlds
over 50 steps, 25 (24 with the first version's per-world mj_step calls), none before its done,
and 233 toppled on both; docs/bench/cpu_grasp_mujoco_checks_2026-12-25.txt.)
Steps of 20 ms or more lose the grasp (the closing fingers knock the glass over) and blow up
(NaN); 5 substeps of 10 ms do not reach the glass in time for 4 resets. So the cheaper settings
that keep 32/32 are 8 substeps (a fifth less physics) and ls_iterations 1; on an H200
(`bench --suite gpu --sections physics`, 2026-12-21, ms a step at 1 / 20 / 80 worlds) the
default is 16.9 / 23.6 / 26.7, 8 substeps 14.0 / 20.3 / 20.4, ls_iterations 1 20.8 / 22.9 / 24.0,
and impl="warp" 8.8 / 10.1 / 11.5: neither JAX setting is taken, Warp is the GPU's choice.
With the defaults a grasp stopped off the exact angle still succeeds from -4 to +4 degrees (16
resets each; 75% at -6, 62% at +6); 8 degrees short, the closing fingertips knock the glass over.
Uniform random actions: 6% success, 50% toppled within 50 steps (an earlier count; the table
above, 64 worlds of other random actions: 12.5% and 48%).

Speed (defaults, uniform random actions, 40-step jit(scan), median of 9 after warm-up):
  one world, no vmap:  open-hand steps 0.60 ms, closed 1.8 ms, random 1.1 ms (~900 steps/s);
                       with jnp.where instead of cond: 1.5 / 2.1 / 1.4 ms, hence the cond.
  jit(vmap), batch 1:  1.7 ms/step (~600 steps/s), pixels on or off: a batched predicate turns
                       the conds into selects, so every step pays 3 phases, as jnp.where would.
  jit(vmap), batch 16: 11.7 ms/step without pixels (~1360 env steps/s), 12.5 ms with (~1290/s).
Rendering a 64x32 frame costs ~0.05 ms. Compiling jit(vmap(step)) takes 15-30 s.

After the glass topples (done) and the hand keeps hitting it, the physics can blow up (NaN qpos,
seen once in 64 random 50-step episodes, never before done); episode masking or auto-reset
discards those states.
"""

from __future__ import annotations

import math
import os
import threading

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx, rollout

from cmc_jax import tasks
from cmc_jax.envs import base
from cmc_jax.envs.warp_render import import_warp

XML_PATH = base.mjcf_path("grasp.xml")

IMAGE_HEIGHT, IMAGE_WIDTH = tasks.spec("grasp").image_shape
"""The paper's 64x32 (width x height) vision sensor, as registered."""
CAMERA = "view"
SHOULDER_LIMIT_DEG = 100.0
"""Range of the controlled shoulder joint, +-100 deg (Sec. V-B)."""
START_DEG = -70.0
"""Shoulder angle at every reset: the hand to the robot's right, open palm facing the table."""
GOAL_RANGE_DEG = (-40.0, 30.0)
"""Shoulder angles at which reset puts the glass in the hand: on the table, ahead of the palm."""
FINGER_OPEN_DEG = -30.0
FINGER_CLOSED_DEG = 40.0
CHECK_DEG = 20.0
"""The success check's shoulder move opposite to the last one (Sec. V-B)."""
SUCCESS_DISTANCE = 0.04
"""||c^t - c^h|| below which the checked grasp is a success (Sec. V-B), metres."""
TOPPLE_TILT_DEG = 45.0
STATE_SIZE = 13

FINGERS = ("r_index1", "r_index2", "r_thumb")
IMPLS = ("jax", "warp", "mujoco")
# How Warp's FFI calls capture CUDA graphs (warp.JaxCallableGraphMode): "default" is MJX's
# choice (WARP on a GPU: a graph replayed only for the buffer addresses it was captured with;
# JAX on the CPU, which runs no graphs); the staged modes copy the arguments into fixed staging
# buffers, inside ("staged") or outside ("staged_ex") the graph, so that one graph serves any
# addresses (GPU only); "none" launches every kernel.
WARP_GRAPHS = {
    "default": None,
    "staged": "WARP_STAGED",
    "staged_ex": "WARP_STAGED_EX",
    "none": "NONE",
}
WARP_PHASES = ("scan", "unrolled")
"""How a Warp step runs its three phases: in a lax.scan (one FFI call site), or unrolled, where
the act phase, which always runs, drops the select that makes XLA copy Data's fields before
the call writes them in place (bit-identical rows; a third fewer copies a step in XLA:CPU's
HLO; opt-in: no faster on an H200, BENCHMARKS.md)."""
_STEP, _LAST_DIR = 0, 1  # userdata slots


def _put_warp(m: mujoco.MjModel, graph: str = "default") -> mjx.Model:
    """The model on MuJoCo Warp, quieter: Warp prints a line per module it loads, and the solver
    a line per loop that reaches its cap, and the caps are this env's settings (the table above).
    Every other overflow (a contact buffer too small for the worlds, say) still prints. `graph`:
    a key of WARP_GRAPHS."""
    warp = import_warp("impl 'warp'")
    from mujoco.mjx.third_party.mujoco_warp._src.types import OverflowType

    name = WARP_GRAPHS[graph]
    mode = None if name is None else getattr(warp.JaxCallableGraphMode, name)
    mx = mjx.put_model(m, impl="warp", graph_mode=mode)
    warn = OverflowType.ALL & ~(OverflowType.ITERATIONS | OverflowType.LS_ITERATIONS)
    return mx.tree_replace({"opt._impl.warn_overflow": int(warn)})


class GraspEnv(base.Env):
    """Grasping a glass with a humanoid's right hand (Sec. V-B). See the module docstring."""

    def __init__(
        self,
        reward: str = "sparse",
        pixels: bool = True,
        episode_length: int = 50,
        max_step_deg: float = 20.0,
        render_quality: str = "fast",
        render_threads: int = 1,
        renderer: str = "gl",
        substeps: int = 10,
        solver_iterations: int = 4,
        ls_iterations: int = 2,
        impl: str = "jax",
        worlds: int = 1,
        warp_graph: str = "default",
        timestep: float | None = None,
        warp_phases: str = "scan",
        physics_threads: int = 1,
    ) -> None:
        """
        Args:
          reward: "sparse" (+1 success, -1 toppled, else 0) or "dense" (else -||c^t - c^h||).
          pixels: render s_t into obs["pixels/view_0"]; False builds no renderer at all.
          episode_length: T, steps before done with truncation.
          max_step_deg: the largest shoulder-target change per step, in degrees, for |a| = 1.
          render_quality: "fast" (no shadows) or "high" (shadow map).
          render_threads: host threads that draw a batch of worlds (same frames for any count).
          renderer: "gl" (OpenGL on the host) or "warp" (MuJoCo Warp's ray tracer on the
            device, no host round trip; needs warp-lang): config.RENDERERS.
          substeps: physics steps (10 ms each) per phase of a step (act, check, release).
          solver_iterations, ls_iterations: MJX Newton solver loop counts (see the table above).
          impl: MJX's backend, "jax" (XLA) or "warp" (MuJoCo Warp's kernels through XLA's FFI,
            on a CUDA GPU or, slowly, on the CPU; needs warp-lang). Warp keeps the contacts of
            all worlds in one buffer that is not batched: vmap worlds with `vmap_reset` and
            `vmap_step`, and select between their data with `select_data`. Or "mujoco":
            MuJoCo's C library on the host (float64), a batch's worlds in one jax.pure_callback
            a step, each world running only the phases it needs (_HostPhases).
          worlds: with impl="warp", how many worlds step together (sizes that buffer).
          warp_graph: with impl="warp", how its calls capture CUDA graphs (WARP_GRAPHS).
          timestep: physics step in seconds (None: the MJCF's 10 ms); with substeps, what one
            phase simulates.
          warp_phases: with impl="warp", the phases in a scan or unrolled (WARP_PHASES).
          physics_threads: with impl="mujoco", host threads stepping a batch's worlds.
        """
        self._init_common(reward, episode_length, max_step_deg)
        if min(substeps, solver_iterations, ls_iterations) < 1:
            raise ValueError("substeps, solver_iterations and ls_iterations must be >= 1")
        if impl not in IMPLS:
            raise ValueError(f"unknown impl {impl!r}; choose one of {IMPLS}")
        if physics_threads < 1:
            raise ValueError(f"physics_threads must be >= 1, got {physics_threads}")
        if worlds < 1:
            raise ValueError(f"worlds must be >= 1, got {worlds}")
        if warp_phases not in WARP_PHASES:
            raise ValueError(f"unknown warp_phases {warp_phases!r}; choose one of {WARP_PHASES}")
        if warp_graph not in WARP_GRAPHS:
            raise ValueError(
                f"unknown warp_graph {warp_graph!r}; choose one of {tuple(WARP_GRAPHS)}"
            )

        m = mujoco.MjModel.from_xml_path(str(XML_PATH))
        if timestep is not None:
            if not 0 < timestep <= 0.05:
                raise ValueError(f"timestep must be in (0, 0.05] s, got {timestep}")
            m.opt.timestep = timestep
        m.opt.iterations = solver_iterations
        m.opt.ls_iterations = ls_iterations
        self._mj_model = m
        self._mjx_model = (
            _put_warp(m, warp_graph) if impl == "warp" else mjx.put_model(m, impl="jax")
        )
        self._substeps = int(substeps)
        self._impl = impl
        self._worlds = int(worlds)
        self._unrolled = impl == "warp" and warp_phases == "unrolled"
        self._host = _HostPhases(self, physics_threads) if impl == "mujoco" else None

        self._shoulder = int(m.joint("r_shoulder").qposadr[0])
        self._fingers = np.array([m.joint(n).qposadr[0] for n in FINGERS])
        self._glass = int(m.joint("glass").qposadr[0])
        # ctrl is [shoulder, fingers...]: the env writes it by position.
        if list(m.actuator_trnid[:, 0]) != [m.joint(n).id for n in ("r_shoulder", *FINGERS)]:
            raise ValueError(
                f"{XML_PATH.name}: actuators must drive r_shoulder, {FINGERS} in order"
            )

        # c^h turns about the shoulder's vertical axis: c^h(q) = S + Rz(q) p. S and p come from
        # the model, so that an edit of the MJCF cannot leave them stale.
        d = mujoco.MjData(m)
        mujoco.mj_kinematics(m, d)
        self._shoulder_pos = np.array(d.body("r_upper_arm").xpos)
        self._hand_offset = np.array(d.site("hand_center").xpos) - self._shoulder_pos
        table = m.geom("table_top")
        self._table_lo = np.array(table.pos[:2] - table.size[:2])
        self._table_hi = np.array(table.pos[:2] + table.size[:2])
        self._glass_z = float(table.pos[2] + m.geom("glass").size[1])
        if impl == "warp":
            per_world = mjx.make_data(m, impl="warp")._impl.naconmax  # Warp's own size for one
            self._data0 = mjx.make_data(m, impl="warp", naconmax=per_world * int(worlds))
        else:
            self._data0 = mjx.make_data(self._mjx_model)

        self._init_renderer(
            pixels, IMAGE_HEIGHT, IMAGE_WIDTH, CAMERA, render_quality, render_threads, renderer
        )

    # -- contract ------------------------------------------------------------------------------
    @property
    def action_size(self) -> int:
        return 2

    @property
    def dt(self) -> float:
        """Seconds of simulated time of one phase (act, check or release) of a step."""
        return float(self._mj_model.opt.timestep) * self._substeps

    @property
    def worlds(self) -> int | None:
        """The most worlds one vmap may step (Warp's contact buffer); None: any number."""
        return self._worlds if self._impl == "warp" else None

    def shared_data_leaf(self, path: jax.tree_util.KeyPath) -> bool:
        if self._impl != "warp":
            return False
        # Data.where reads the same table: mjx's list of Warp's per-world fields.
        from mujoco.mjx._src.types import tree_path_to_attr_str
        from mujoco.mjx.warp import types as warp_types

        return not warp_types._BATCH_DIM["Data"].get(tree_path_to_attr_str(path), True)

    def select_data(self, pred: jax.Array, a: mjx.Data, b: mjx.Data) -> mjx.Data:
        """a where pred, else b; Warp's shared contact buffer is b's (the newer's) either way."""
        if self._impl == "warp":
            return b.where(pred, a)
        return super().select_data(pred, a, b)

    def reset(self, rng: jax.Array) -> base.State:
        lo, hi = np.radians(GOAL_RANGE_DEG)
        goal = jax.random.uniform(rng, (), minval=lo, maxval=hi)
        start = jnp.asarray(math.radians(START_DEG), jnp.float32)
        glass = self.hand_center(goal).at[2].set(self._glass_z)
        d = self._data0
        qpos = d.qpos.at[self._shoulder].set(start)
        qpos = qpos.at[self._fingers].set(math.radians(FINGER_OPEN_DEG))
        qpos = qpos.at[self._glass : self._glass + 7].set(
            jnp.concatenate([glass, jnp.array([1.0, 0.0, 0.0, 0.0])])
        )
        data = d.replace(
            qpos=qpos,
            ctrl=self._ctrl(start, jnp.zeros((), bool)),
            userdata=jnp.array([0.0, 1.0]),
        )
        # Positions are all a reset needs (mjx.step recomputes the rest).
        data = mjx.kinematics(self._mjx_model, data)
        zero = jnp.zeros((), jnp.float32)
        distance, _ = self._measure(data.qpos)
        metrics = self._metrics(zero > 0, zero > 0, zero > 0, distance)
        return base.State(data, self._observe(data), zero, zero, metrics, {"truncation": zero})

    def step(self, state: base.State, action: jax.Array) -> base.State:
        action = jnp.clip(action, -1.0, 1.0)
        lim = math.radians(SHOULDER_LIMIT_DEG)
        prev = state.data.ctrl[0]
        target = jnp.clip(prev + action[0] * self._max_step, -lim, lim)
        moved = target - prev
        last_dir = jnp.where(jnp.abs(moved) > 1e-6, jnp.sign(moved), state.data.userdata[_LAST_DIR])
        back = jnp.clip(target - last_dir * math.radians(CHECK_DEG), -lim, lim)
        close = action[1] > 0.0
        yes = jnp.ones((), bool)

        # Phases: 0 act (target, command); 1 check (back, closed), only after a close;
        # 2 release (target, open), only after a failed check.
        def phase(carry, k):
            data, success = carry
            shoulder = jnp.stack([target, back, target])[k]
            hand = jnp.stack([close, yes, ~yes])[k]
            active = jnp.stack([yes, close, close & ~success])[k]
            if self._impl == "warp":
                # Warp's FFI call sits in a custom_vmap, whose batching rule cannot take a
                # cond's batched branches; under vmap a cond is this select anyway. Unrolled,
                # the act phase (k = 0, a Python int) always runs, so it has no select.
                moved = self._simulate(data, shoulder, hand)
                data = (
                    moved if self._unrolled and k == 0 else self.select_data(~active, data, moved)
                )
            else:
                data = jax.lax.cond(
                    active, lambda d: self._simulate(d, shoulder, hand), lambda d: d, data
                )
            distance, toppled = self._measure(data.qpos)
            checked = close & (distance < SUCCESS_DISTANCE) & ~toppled
            return (data, jnp.where(k == 1, checked, success)), distance

        if self._host is not None:
            data, success, distances = self._host.step(state.data, target, back, close)
        elif self._unrolled:
            # A select keeps its phase's input alive, so XLA copies each of Data's fields before
            # the FFI call writes them in place (114 copies a phase in XLA:CPU's HLO at 2
            # worlds); the act phase's select chose nothing. One FFI call a phase to trace.
            carry, distances = (state.data, ~yes), []
            for k in range(3):
                carry, distance = phase(carry, k)
                distances.append(distance)
            (data, success), distances = carry, jnp.stack(distances)
        else:
            (data, success), distances = jax.lax.scan(phase, (state.data, ~yes), jnp.arange(3))
        steps = state.data.userdata[_STEP] + 1
        data = data.replace(userdata=jnp.stack([steps, last_dir]))

        distance, toppled = self._measure(data.qpos)
        toppled = toppled & ~success
        grasped = close & (distances[0] < SUCCESS_DISTANCE)
        metrics = self._metrics(success, toppled, grasped, distance)
        timeout = steps >= self._episode_length
        terminal = success | toppled
        return state.replace(
            data=data,
            obs=self._observe(data),
            reward=metrics[f"reward/{self._reward_kind}"],
            done=(terminal | timeout).astype(jnp.float32),
            # Wrappers may have added keys (Brax's EvalWrapper: metrics["reward"]); keep them.
            metrics={**state.metrics, **metrics},
            info={**state.info, "truncation": (timeout & ~terminal).astype(jnp.float32)},
        )

    # -- geometry --------------------------------------------------------------------------------
    def hand_center(self, shoulder: jax.Array, xp=jnp) -> jax.Array:
        """c^h (world, m) [..., 3] at shoulder angles [...] (rad); xp: jax.numpy, or numpy on
        the host."""
        c, s = xp.cos(shoulder), xp.sin(shoulder)
        px, py, pz = self._hand_offset
        offset = xp.stack([c * px - s * py, s * px + c * py, xp.full_like(c, pz)], axis=-1)
        return xp.asarray(self._shoulder_pos, offset.dtype) + offset

    def grasp_angle(self, glass_xy: jax.Array) -> jax.Array:
        """The shoulder angle (rad) that puts c^h over a glass at glass_xy [..., 2] (world, m)."""
        rel = glass_xy - jnp.asarray(self._shoulder_pos[:2], jnp.float32)
        px, py, _ = self._hand_offset
        return jnp.arctan2(rel[..., 1], rel[..., 0]) - math.atan2(py, px)

    def scripted_action(self, obs_state: jax.Array, close_at: float = 1e-4) -> jax.Array:
        """The scripted grasp of the tables above, from obs["state"] [..., 13]: move the shoulder
        target onto the glass's `grasp_angle` (at most the max step a step), then close."""
        err = self.grasp_angle(obs_state[..., 9:11]) - obs_state[..., 1]
        close = jnp.where(jnp.abs(err) < close_at, 1.0, -1.0)
        return jnp.stack([jnp.clip(err / self._max_step, -1.0, 1.0), close], axis=-1)

    # -- pieces ----------------------------------------------------------------------------------
    def _ctrl(self, shoulder_target: jax.Array, close: jax.Array, xp=jnp) -> jax.Array:
        """ctrl [..., 4] for shoulder targets and close commands [...]."""
        finger = xp.where(close, math.radians(FINGER_CLOSED_DEG), math.radians(FINGER_OPEN_DEG))
        finger = xp.asarray(finger, shoulder_target.dtype)[..., None]
        fingers = xp.broadcast_to(finger, (*finger.shape[:-1], len(FINGERS)))
        return xp.concatenate([shoulder_target[..., None], fingers], axis=-1)

    def _simulate(self, data: mjx.Data, shoulder_target: jax.Array, close: jax.Array) -> mjx.Data:
        """One phase: hold the targets for `substeps` physics steps."""
        data = data.replace(ctrl=self._ctrl(shoulder_target, close))
        return jax.lax.fori_loop(0, self._substeps, lambda _, d: mjx.step(self._mjx_model, d), data)

    def _cos_tilt(self, qpos: jax.Array) -> jax.Array:
        """z-component of the glass's axis, from the free joint's quaternion (w, x, y, z)."""
        x, y = qpos[..., self._glass + 4], qpos[..., self._glass + 5]
        return 1.0 - 2.0 * (x * x + y * y)

    def _measure(self, qpos: jax.Array, xp=jnp) -> tuple[jax.Array, jax.Array]:
        """(||c^t - c^h||, toppled) from qpos [..., nq]: exact after a phase, where xpos lags
        one substep. xp: jax.numpy, or numpy on the host (impl 'mujoco')."""
        glass = qpos[..., self._glass : self._glass + 3]
        distance = xp.linalg.norm(glass - self.hand_center(qpos[..., self._shoulder], xp), axis=-1)
        tilted = self._cos_tilt(qpos) < math.cos(math.radians(TOPPLE_TILT_DEG))
        lo, hi = glass[..., :2] < self._table_lo, glass[..., :2] > self._table_hi
        return distance, tilted | xp.any(lo, axis=-1) | xp.any(hi, axis=-1)

    def _metrics(self, success, toppled, grasped, distance) -> dict[str, jax.Array]:
        f32 = lambda x: jnp.asarray(x, jnp.float32)
        sparse = jnp.where(success, 1.0, jnp.where(toppled, -1.0, 0.0))
        dense = jnp.where(success | toppled, sparse, -distance)
        return {
            "success": f32(success),
            "distance": f32(distance),
            "toppled": f32(toppled),
            "grasped": f32(grasped),
            "reward/dense": f32(dense),
            "reward/sparse": f32(sparse),
        }

    def _observe(self, data: mjx.Data) -> base.Observation:
        qpos = data.qpos
        shoulder = qpos[self._shoulder]
        glass = qpos[self._glass : self._glass + 3]
        state = jnp.concatenate(
            [
                jnp.stack([shoulder, data.ctrl[0], (data.ctrl[1] > 0).astype(qpos.dtype)]),
                qpos[self._fingers],
                glass - self.hand_center(shoulder),
                glass,
                self._cos_tilt(qpos)[None],
            ]
        ).astype(jnp.float32)
        obs = {"state": state}
        if self._renderer is not None:
            obs["pixels/view_0"] = self._renderer.render(qpos, data.mocap_pos)
        return obs


def physics_threads_setting(threads: int | str, backend: str | None = None) -> int:
    """EnvConfig.physics_threads on `backend` (default: JAX's), 'auto' resolved: min(8, the
    CPUs) on an accelerator, where the host steps the worlds while the card waits (an H100
    machine's 20 worlds 5.46 -> 2.18 ms a step on 8 threads; the acting step slower on 12 and
    16), and 1 on a CPU, whose cores XLA's own threads share (on the 2-core CPU a second thread
    gained nothing inside a program). Rows are the same for every count."""
    if threads != "auto":
        return int(threads)
    if (backend or jax.default_backend()) == "cpu":
        return 1
    return min(8, os.cpu_count() or 1)


class _HostPhases:
    """impl 'mujoco': a grasp step's phases in MuJoCo's C library on the host, every world of a
    batch in one jax.pure_callback (vmap_method 'broadcast_all', as the OpenGL renderer's).

    MJX's batched worlds all pay three phases a step (under vmap a phase's cond is a select), and
    on a card each physics step is ~80 launches of tiny kernels whatever the batch (BENCHMARKS.md,
    "grasp's physics"); here a world runs the check only after a close and the release only
    after a failed check. The physics runs in MuJoCo's rollout (mujoco.rollout: mj_step calls
    under held targets, the worlds spread over `threads` threads of its C++ pool, no Python or
    GIL between them): one call for the act phase of every world, then one for the closed
    worlds' check and release back to back (2 x `substeps` steps; a world whose check succeeds
    keeps its state after the check, and the release it also ran is dropped: successes are
    rare, and a call less is a host round of the pool and numpy less). The measures of all
    worlds follow each call in numpy.

    What crosses is what the step reads and writes, packed into one float32 array each way (one
    copy to the host and one back a step, not one per array): qpos, qvel, time, and ctrl (the
    last phase's targets, as the scanned phases leave it); the rest of Data (xpos, contacts,
    ...) is not kept, and nothing in this env reads it (observations, measures and both
    renderers read qpos, ctrl and mocap_pos). Rollout returns states without the solver's warm
    start, so each call's first physics step starts the Newton solver cold (from zero: MuJoCo
    then takes the smooth acceleration, the better of the two) and data.qacc_warmstart is left
    as it came; the other steps, the release after the check among them, warm-start as mj_step
    does. A world that MuJoCo finds unstable (a bad position, velocity or acceleration, which
    it answers by resetting the world to qpos0 and time 0) gets NaN qpos and qvel from then on,
    as MJX's physics would hold after the same blow-up (seen by its clock: _rollout). The host
    computes in float64 and hands float32 back, so a trajectory is MuJoCo's to rounding, not
    MJX's: the same model, another implementation (the scripted grasp's table holds:
    tests/test_grasp.py)."""

    def __init__(self, env: GraspEnv, threads: int = 1) -> None:
        self._env = env
        self._model = m = env.mj_model
        if m.na or m.nmocap or m.nplugin:  # state the callback would not carry across steps
            raise ValueError(
                f"impl 'mujoco' carries qpos, qvel and time only; this model has "
                f"{m.na} activations, {m.nmocap} mocap bodies, {m.nplugin} plugins"
            )
        spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        if mujoco.mj_stateSize(m, spec) != 1 + m.nq + m.nv:  # rollout's [time, qpos, qvel]
            raise ValueError("impl 'mujoco' carries time, qpos and qvel; this model has more state")
        self._threads = int(threads)
        self._pool = None  # rollout's thread pool (none: the calling thread), made on first use
        self._datas = [mujoco.MjData(m) for _ in range(self._threads)]  # one a pool thread
        self._lock = threading.Lock()  # one set of MjData: XLA may call from several threads
        # the packed arrays' fields, in order: to the host, and back
        self._in = (m.nq, m.nv, 1, 1, 1, 1)  # qpos, qvel, time, target, back, close
        self._out = (m.nq, m.nv, 1, m.nu, 3, 1)  # qpos, qvel, time, ctrl, distances, success

    def step(self, data: mjx.Data, target, back, close):
        """(data, success, distances [3]) after the step's phases, as the scanned phases give."""
        scalars = (data.time, target, back, close.astype(jnp.float32))
        sent = jnp.concatenate([data.qpos, data.qvel, jnp.stack(scalars)]).astype(jnp.float32)
        got = jax.pure_callback(
            self._call,
            jax.ShapeDtypeStruct((sum(self._out),), jnp.float32),
            sent,
            vmap_method="broadcast_all",
        )
        qpos, qvel, time, ctrl, distances, success = _split(got, self._out)
        data = data.replace(qpos=qpos, qvel=qvel, time=time[0], ctrl=ctrl)
        return data, success[0] > 0, distances

    def _call(self, sent: np.ndarray) -> np.ndarray:
        """The callback: _run on the unpacked fields of `sent` [..., sum(_in)], packed back."""
        # jax hands a callback jax Arrays: split as one, each field would be a jax op (~0.1 ms
        # each, 0.6 ms a step on the 2-core CPU), so the array becomes numpy's first
        sent = np.asarray(sent)
        qpos, qvel, time, target, back, close = _split(sent, self._in)
        out = self._run(qpos, qvel, time[..., 0], target[..., 0], back[..., 0], close[..., 0] > 0)
        batch = np.shape(close)[:-1]
        flat = [np.reshape(x, (*batch, k)) for x, k in zip(out, self._out, strict=True)]
        return np.concatenate(flat, axis=-1).astype(np.float32)

    def _run(self, qpos, qvel, time, target, back, close):
        """The scanned phases' logic (GraspEnv.step) on numpy arrays of any batch shape: (qpos,
        qvel, time, ctrl, distances [3], success) after the step. Its numpy is done once for
        all three phases (their ctrl, then their measures): each numpy call costs a step its
        few microseconds on the host, which on the card hosts is 1.1-2x the CI machine's."""
        env, m = self._env, self._model
        batch = np.shape(close)
        n = int(np.prod(batch, dtype=int))
        # one row a world: MuJoCo's physics state [time, qpos, qvel] (mjSTATE_FULLPHYSICS)
        state = np.empty((n, 1 + m.nq + m.nv))
        state[:, 0] = np.reshape(time, n)
        state[:, 1 : 1 + m.nq] = np.reshape(qpos, (n, m.nq))
        state[:, 1 + m.nq :] = np.reshape(qvel, (n, m.nv))
        target = np.reshape(target, n).astype(np.float64)
        close = np.reshape(close, n).astype(bool)
        # each phase's ctrl [n, 3 (act, check, release), nu]
        targets = np.stack([target, np.reshape(back, n).astype(np.float64), target], axis=1)
        closes = np.stack([close, np.ones(n, bool), np.zeros(n, bool)], axis=1)
        ctrl = env._ctrl(targets, closes, np)
        live = lambda s: np.isfinite(s).all(axis=1)  # noqa: E731
        # (a blown-up world's NaNs stay as they are, as MJX's would, and unwarned)
        go = np.flatnonzero(live(state))
        if go.size:
            state[go] = self._rollout(state[go], ctrl[go, :1])[:, 0]
        go = np.flatnonzero(close & live(state))
        ends = np.stack([state, state, state])  # after the act phase, the check, the release
        if go.size:
            ends[1:, go] = self._rollout(state[go], ctrl[go, 1:]).transpose(1, 0, 2)
        distance, toppled = env._measure(ends[:, :, 1 : 1 + m.nq], np)  # [3, n] each
        success = close & (distance[1] < SUCCESS_DISTANCE) & ~toppled[1]
        state = np.where(success[:, None], ends[1], ends[2])
        distances = np.stack([distance[0], distance[1], np.where(success, *distance[1:])], axis=1)
        f32 = lambda x, *shape: x.reshape((*batch, *shape)).astype(np.float32)  # noqa: E731
        return (
            f32(state[:, 1 : 1 + m.nq], m.nq), f32(state[:, 1 + m.nq :], m.nv), f32(state[:, 0]),
            f32(ctrl[:, 2], m.nu), f32(distances, 3), success.reshape(batch),
        )  # fmt: skip

    def pool(self) -> rollout.Rollout:
        """rollout's thread pool (nthread 0: the calling thread alone), made on first use. A
        pool made inside a program is made from XLA's callback thread, whose threads inherit
        that thread's CPU affinity and scheduling (bench_host_context times both)."""
        if self._pool is None:
            self._pool = rollout.Rollout(nthread=self._threads if self._threads > 1 else 0)
        return self._pool

    def _rollout(self, state: np.ndarray, ctrl: np.ndarray) -> np.ndarray:
        """Each world's state [time, qpos, qvel] after each of its phases, [n, phases, state]:
        `substeps` physics steps under each phase's ctrl [n, phases, nu], one after another."""
        m, steps = self._model, self._env._substeps
        n, total = len(state), steps * ctrl.shape[1]
        start = state.copy()
        start[:, 0] += m.opt.timestep / 2  # nothing in the model reads the time (see below)
        out = np.empty((n, total, state.shape[1]))
        with self._lock:
            # the shapes are right by construction, so rollout's Python checks are skipped
            # (~30 us a call, a third of a world's phase)
            self.pool().rollout(
                [m] * n, self._datas, start, np.repeat(ctrl, steps, axis=1), nstep=total,
                initial_warmstart=np.zeros((n, m.nv)), state=out,
                sensordata=np.empty((n, total, m.nsensordata)), skip_checks=True,
                chunk_size=max(1, n // (10 * self._threads)),  # rollout's own default
            )  # fmt: skip
        ends = out[:, steps - 1 :: steps].copy()
        # MuJoCo found the world unstable (mj_checkPos, Vel, Acc): it reset it to qpos0 and time
        # 0, and rollout stopped it there (its later states repeat that one). MJX's would hold
        # NaNs by now, so it does here too, from the phase it blew up in: the same blow-up, for
        # the episode's masking to discard, not a world teleported to its start. Its clock
        # shows it: started half a step late, the world is then at least a quarter step
        # behind, even one reset at the first substep of its episode (time 0) with one substep.
        dt = m.opt.timestep
        behind = out[:, :, 0] < start[:, :1] + dt * np.arange(1, total + 1) - dt / 4
        ends[np.logical_or.accumulate(behind, axis=1)[:, steps - 1 :: steps], 1:] = np.nan
        ends[:, :, 0] = state[:, None, 0] + (ends[:, :, 0] - start[:, None, 0])
        return ends


def _split(x, sizes):
    """x [..., sum(sizes)] split along its last axis into arrays of those sizes (slices: a jax
    or numpy array's own, cheaper on the host than np.split's)."""
    ends = np.cumsum(sizes).tolist()
    return [x[..., end - k : end] for end, k in zip(ends, sizes, strict=True)]
