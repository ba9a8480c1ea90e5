"""Configuration: frozen dataclasses with the paper's defaults, and the three presets.

Every field's docstring names the paper's symbol where there is one (Hafez et al., "Curious
Meta-Controller", Experiments section). Values that follow from others (image shape of a task,
action scale in radians, ...) are computed by functions, never written back into a config.

Presets (two faithful readings of the method, and two cheaper ones):
  paper()   -- the paper's text: every hyperparameter of its Experiments section, 15 + 10 updates
               per time step (Algorithm 1), targets moved once per step (line 26), the planner in
               the units sent to the environment.
  authors() -- the authors' public code where the text is silent or where the code shows what was
               run: learning once per episode, a small autoencoder and heads, the planner's loss
               and step, the prediction error and LP scaling of the code (see its docstring).
  fast()    -- the paper's method (all of Algorithm 1, same losses and switch), made cheap enough
               for a single GPU command: strided convolutions, smaller replay, fewer updates.
  ci()      -- tiny networks and episodes so the whole test-suite runs on a 2-core CPU;
               `tiny(cfg)` shrinks any preset the same way, keeping its method choices.
"""

from __future__ import annotations

import dataclasses
import functools
import typing
from typing import Literal

from cmc_jax import tasks

PLAYGROUND_PREFIX = "playground:"
"""Prefix of MuJoCo Playground task names, "playground:<EnvName>" (envs/playground_adapter.py)."""


def is_playground_task(task: str) -> bool:
    return task.startswith(PLAYGROUND_PREFIX) and len(task) > len(PLAYGROUND_PREFIX)


class ConfigError(ValueError):
    """A configuration value that the method cannot run with."""


def _check(cond: bool, msg: str) -> None:
    if not cond:
        raise ConfigError(msg)


@functools.cache
def _literal_fields(section: type) -> dict[str, tuple]:
    """The `Literal` fields of a config section with their values, read from the annotations:
    a field's annotation is the only list of its choices (the CLI's, the checks', the sweeps')."""
    hints = typing.get_type_hints(section)
    return {
        f.name: typing.get_args(hints[f.name])
        for f in dataclasses.fields(section)
        if typing.get_origin(hints[f.name]) is Literal
    }


def choices(section: type, name: str) -> tuple:
    """The values the `Literal` field `name` of a config section allows."""
    return _literal_fields(section)[name]


def _check_choices(section: object) -> None:
    """Each `Literal` field of `section` must hold one of its choices: the annotation alone does
    not check (a frozen dataclass takes any value, and configs are built from json and code too,
    not only by tyro)."""
    for name, options in _literal_fields(type(section)).items():
        value = getattr(section, name)
        _check(value in options, f"unknown {name} {value!r}; choose one of {options}")


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    task: str = "reach"
    """'reach' (3-DoF arm, Sec. V-A), 'grasp' (NICO-like hand, Sec. V-B), 'playground:<EnvName>'."""
    reward: Literal["dense", "sparse"] = "sparse"
    """Reward setting: 'dense' (+1 success else -||c^t - c^g||) or 'sparse' (+1 success else 0)."""
    obs: Literal["pixels", "state"] = "pixels"
    """'pixels' (the paper: RGB image s_t) or 'state' (low-dimensional state, for baselines)."""
    episode_length: int = 50
    """T: maximum steps per episode (the paper runs 50 steps per episode)."""
    max_step_deg: float = 20.0
    """Maximum step: the actor's tanh output in [-1, 1] is multiplied by this many degrees."""
    render_quality: Literal["fast", "high"] = "fast"
    """'fast' (no shadows: ~10x cheaper under Mesa's CPU rasterizer) or 'high' (shadow map)."""
    render_threads: int = 1
    """Host threads that draw a step's frames, each its own part of the worlds with its own GL
    contexts (envs/render.py); the frames are the same for every count. A frame's cost is mostly
    the host CPU's scene building and GL calls, one world after another: 20 runs' frames were
    60% of their acting step on an H200 (BENCHMARKS.md, 2026-12-23). On an H100 more threads are
    slower (20 reach runs' frames: 4.9 ms a step on 1 thread, 12.0 on 2, 24.3 on 8, the same
    run), presumably the driver serialising the threads' EGL contexts; `renderer='warp'` is the
    lever there (0.64 ms)."""
    renderer: Literal["gl", "warp"] = "gl"
    """Who draws s_t: 'gl' (OpenGL on the host through EGL, bit-identical to mujoco.Renderer: the
    device waits for the host every step) or 'warp' (MuJoCo Warp's ray tracer on the device, no
    host round trip, one sample a pixel: hard edges, a few percent of pixels off OpenGL's;
    envs/warp_render.py). Needs warp-lang (the ecosystem extra). A run's frames, and so its
    results, depend on it. H100, 20 authors reach pixel runs: physics and frames 4.89 -> 0.64 ms
    a step, the protocol's 10K episodes 2.67 -> 1.92 h (with the planner unrolled); the same 5
    seeds learned alike on both for 440 episodes (BENCHMARKS.md, 2026-12-23)."""
    impl: Literal["jax", "warp", "mujoco"] = "jax"
    """grasp's physics: MJX's 'jax' (XLA) or 'warp' (MuJoCo Warp's CUDA kernels through XLA's FFI;
    on the CPU it runs, slowly, for tests; needs warp-lang, the ecosystem extra), or 'mujoco':
    MuJoCo's C library on the host, a batch's worlds in one jax.pure_callback a step, each world
    running only the phases it needs (envs/grasp.py's _HostPhases, in mujoco.rollout; float64
    on the host, float32 in the state; Data keeps qpos, qvel, time and ctrl, nothing else). On
    an H200 Warp's step is 2.3x faster than 'jax' at 20 worlds; on the 2-core CPU 'mujoco' takes
    20 worlds' random step from MJX's 13.0-13.8 to 2.5-4.0 ms on 2 threads, and on an H100 the
    20-run grasp pixel acting step from Warp's 14.3 to 3.4-3.6 ms (8 threads; how fast depends on
    the machine's host: 4.7-5.7 ms on an H200's; BENCHMARKS.md, 2026-12-25 fourth)."""
    physics_threads: int | Literal["auto"] = "auto"
    """impl='mujoco' only: threads of MuJoCo rollout's C++ pool that step a batch's worlds (the
    same rows for every count). 'auto' (envs/grasp.py's physics_threads_setting): min(8, the
    CPUs) on a GPU, where the host steps while the card waits (an H100 host's 20 worlds 5.46 ->
    2.18 ms a step on 8 threads; 12 and 16 slower in the acting step), and 1 on a CPU, whose
    cores XLA's own threads share (2 threads gained nothing inside a program on the 2-core CPU)."""
    warp_graph: Literal["default", "staged", "staged_ex", "none"] = "default"
    """impl='warp' only: how Warp's calls capture CUDA graphs (envs/grasp.py's WARP_GRAPHS):
    'default' (MJX's: on a GPU a graph is replayed only for the buffer addresses it was captured
    with), 'staged' / 'staged_ex' (fixed staging buffers, the copies inside / outside the graph;
    GPU only), 'none' (no graph). Same physics; only the launch path differs."""
    warp_phases: Literal["scan", "unrolled"] = "scan"
    """impl='warp' only: grasp's three phases a step in a lax.scan, or unrolled, where the act
    phase drops the select that makes XLA copy every Data field around MJX's Warp call (a third
    fewer copies a step in XLA:CPU's HLO; bit-identical rows; opt-in: on an H200 it gained
    nothing, 8.61 / 11.20 / 12.19 ms a step at 1 / 20 / 80 worlds against 9.91 / 10.99 / 11.37
    scanned, 2026-12-24; envs/grasp.py's WARP_PHASES)."""

    def __post_init__(self) -> None:
        # Playground names are checked against its registry when the env is built: importing it
        # here would make every config pay for importing Brax and Playground.
        _check(
            self.task in tasks.names() or is_playground_task(self.task),
            f"unknown task {self.task!r}; choose one of {tasks.names()} or "
            f"'{PLAYGROUND_PREFIX}<EnvName>' (a MuJoCo Playground env)",
        )
        _check(
            not (is_playground_task(self.task) and self.obs == "pixels"),
            f"task {self.task!r} offers state observations only: pass --obs state",
        )
        _check_choices(self)
        _check(
            self.episode_length >= 1, f"episode_length T must be >= 1, got {self.episode_length}"
        )
        _check(self.max_step_deg > 0, f"max_step_deg must be > 0, got {self.max_step_deg}")
        for name, auto in (("render_threads", False), ("physics_threads", True)):
            n = getattr(self, name)
            ok = isinstance(n, int) and not isinstance(n, bool) and n >= 1
            ok = ok or (auto and n == "auto")
            _check(ok, f"{name} must be an int >= 1{' or auto' if auto else ''}, got {n!r}")
        _check(
            self.renderer == "gl" or self.render_threads == 1,
            f"render_threads {self.render_threads} is the 'gl' renderer's; 'warp' takes 1",
        )
        _check(
            self.impl == "jax" or self.task == "grasp",
            f"impl {self.impl!r} is grasp's only (reach has no contacts to speed up); "
            "drop --config.env.impl",
        )
        _check(
            self.physics_threads in (1, "auto") or self.impl == "mujoco",
            f"physics_threads {self.physics_threads} needs impl 'mujoco'",
        )
        _check(
            self.warp_graph == "default" or self.impl == "warp",
            f"warp_graph {self.warp_graph!r} needs impl 'warp'",
        )
        _check(
            self.warp_phases == "scan" or self.impl == "warp",
            f"warp_phases {self.warp_phases!r} needs impl 'warp'",
        )


@dataclasses.dataclass(frozen=True)
class AgentConfig:
    actor: Literal["ddpg", "cacla"] = "cacla"
    """The actor rule: 'ddpg' (the deterministic policy gradient, Sec. III-B, eq. 2) or 'cacla'
    (off-policy CACLA, Sec. III-C: mu moves toward a_t where A_hat_t > 0). Whether the planner,
    the latent model and LP run beside it (Algorithm 1) is CMCConfig.enabled."""
    gamma: float = 0.99
    """gamma: discount factor (the paper's eq. 7 drops it; we use it, see README)."""
    tau: float = 1e-3
    """tau: soft target-network update rate, theta' <- tau theta + (1 - tau) theta'."""
    lambda_rec: float = 0.1
    """lambda_rec: weight of the reconstruction loss L_rec in L_combined (eq. 8)."""
    lambda_critic: float = 1.0
    """lambda_critic: weight of the critic loss L_critic in L_combined (eq. 8)."""
    lr_critic: float = 1e-3
    """Adam learning rate of the critic and the shared autoencoder (omega, omega~, theta^Q)."""
    lr_actor: float = 1e-4
    """Adam learning rate of the actor theta^mu."""
    batch_size: int = 256
    """n: minibatch size of every update."""
    learn_every: Literal["step", "episode"] = "step"
    """When the learners train: 'step' (the paper's text: "15 optimization steps on the critic and
    actor networks and 10 steps on the model network per timestep", Algorithm 1 line 25) or
    'episode' (the authors' code, mbhafez/Imagination-Arbitration im2c.py and SynecFD/
    Master-Thesis-CMC cmc.py: one learning phase after each episode ends). A learning phase runs
    `updates_per_step` actor-critic steps, `actor_updates` actor-only steps and the model's
    `model_updates_per_step` steps."""
    updates_per_step: int = 15
    """Actor-critic optimisation steps per learning phase (an env step, or an episode under
    learn_every='episode'). Each updates the critic and autoencoder by L_combined and, unless
    `actor_updates` is set, the actor too (paper: 15)."""
    actor_updates: int | None = None
    """None: the actor steps together with the critic in each of `updates_per_step` (the paper's
    "15 optimization steps on the critic and actor"). A number: the phase's actor-critic steps
    train the critic and autoencoder only, then this many actor-only steps follow (the authors'
    code: 5 critic steps, then 15 actor steps)."""
    target_update: Literal["per_phase", "per_gradient_step"] = "per_phase"
    """When omega', theta^Q', theta^mu' move by theta' <- tau theta + (1 - tau) theta':
    'per_phase' once after each learning phase (Algorithm 1 line 26, "Update parameters of the
    target networks", after line 25's training of the time step; once per episode in the
    authors' code) or 'per_gradient_step' after each actor-critic step (DDPG's habit; what we
    did before 2026-12-15)."""
    replay_capacity: int = 100_000
    """Size of the replay memory R, in transitions."""
    warmup_steps: int = 256
    """Transitions stored before the first update (not in the paper; at least one minibatch)."""
    conv_features: tuple[int, ...] = (16, 16, 16)
    """Filters of the encoder f's conv layers (paper: 7 conv layers over f and g; counts lost)."""
    conv_strides: tuple[int, ...] = (1, 1, 1)
    """Strides of the encoder's conv layers (paper: 1; the decoder mirrors them)."""
    decoder_features: tuple[int, ...] = (16, 16, 16)
    """Filters of the decoder g's hidden conv layers; a final conv to 3 channels follows."""
    kernel_size: int = 3
    """Square kernel size of every conv layer."""
    latent_dim: int = 32
    """dim(phi): the latent encoding phi_s = f(s | omega) (paper: 32)."""
    critic_hidden: int = 64
    """Hidden units of the critic head Q(phi, a) (one ReLU layer, then a linear output)."""
    actor_hidden: int = 64
    """Hidden units of the actor mu(phi) (2 dense layers: hidden, then tanh output)."""
    actor_activation: Literal["relu", "tanh"] = "relu"
    """The actor's hidden activation: 'relu' (the paper: "All dense layers use ReLU activations
    except the actor's and critic's output layers") or 'tanh' (the authors' networks.py)."""
    decoder_output: Literal["linear", "sigmoid"] = "linear"
    """The decoder's last conv: 'linear' (ours, see networks.py) or 'sigmoid' (the authors'
    networks.py; the target s / 255 is in [0, 1])."""
    reuse_minibatch: bool = False
    """False: every optimisation step samples its own minibatch. True: a learning phase samples
    ONE minibatch and every step of it trains on that one (the authors' Keras
    `fit(batch, epochs=N)`, SynecFD/Master-Thesis-CMC cmc.py `replay`)."""
    cacla_advantage: Literal["paper", "td_error"] = "paper"
    """CACLA's A_hat: 'paper' (r + gamma Q(s', mu(s')) - Q(s, mu(s)), current networks, Sec. III-C)
    or 'td_error' (the critic's TD error at the stored action, y - Q(s, a) with y from the target
    networks: what the authors' cmc.py computes)."""
    cacla_mean: Literal["batch", "positives"] = "batch"
    """How CACLA's loss averages: 'batch' (over all n samples, zeros included: cacla.py) or
    'positives' (over the samples with A_hat > 0 only: the authors fit the actor on those)."""
    state_hidden: int = 64
    """Hidden units of the state encoder used when obs='state' (replaces the conv encoder)."""
    noise_std: float = 1.0
    """Std of the exploration noise N(0, sigma^2), in degrees (Algorithm 1 line 19: N(0, 1))."""
    decoder_upsample: Literal["repeat", "transpose"] = "repeat"
    """How the decoder g undoes a stride: 'repeat' (nearest-neighbour upsampling, then a stride-1
    conv; computed as one low-resolution conv and depth-to-space, networks.UpsampleConv) or
    'transpose' (a strided transposed conv). The paper does not say; 'repeat' is our
    default because the gradient of XLA's strided transposed conv is slow at fast's 32 channels,
    on the GPU and the CPU alike (BENCHMARKS.md, the decoder rows). The tiny ci preset (4
    channels) is faster with 'transpose' and uses it. Stride 1 (paper preset): no upsampling,
    both are the same network."""
    conv_pack: int | Literal["auto"] = "auto"
    """1: plain convs. p > 1 (stride-1 convs only: the `paper` and `authors` autoencoders, with
    p dividing the image's height and width): every conv runs on maps packed by space-to-depth,
    [B, H / p, W / p, p^2 C], with a kernel that computes the same stride-1 conv there
    (networks.packed_kernel): the same network and parameters, p^2 times the FLOPs, p^2 times the
    channels (the authors' 3-16 become 12-64 at p = 2), the same bytes. 'auto' (default): 2 on a
    GPU where the convs allow it, else 1 (networks.conv_settings). On an H100 packing by 2 took
    the authors' update at batch 256 from 9.7 to 7.2 ms in fp32 and from 9.3 to 4.5 in bf16
    (the paper's: 14.1 to 10.5, 9.7 to 6.5; 4 was within 3% of 2 for the authors' and slower
    for the paper's); on the 2-core CPU it is 2.4x slower (BENCHMARKS.md, "conv_pack")."""
    conv_s2d: bool | Literal["auto"] = "auto"
    """True: a strided autoencoder's 3-channel convs run on maps packed by space-to-depth: each
    strided conv of the encoder as a stride-1 conv of its input packed by the stride
    (networks.conv_s2d; the first conv reads 12 channels, not the image's 3), and the 'repeat'
    decoder's output conv on its last conv's own packed output (ConvDecoder.pack_output: the
    full-resolution hidden map is never unpacked, only the 3-channel image). The same network,
    the same parameters; the same values to float rounding (tests/test_networks.py). 'auto'
    (default): on a GPU, off elsewhere (networks.s2d_setting). H200, 2026-12-23, the same run
    (BENCHMARKS.md): the fast decoder's forward and backward at batch 256 in bf16 2.42 -> 1.88
    ms (1.29x), the whole fast update 4.20 -> 4.03 ms (1.04x, within one call's noise), a
    5-seed `fast` reach pixel episode with fp32 convs 0.777 -> 0.688 s (1.13x); at the GPU
    defaults (bf16, 2026-12-24) 0.650 -> 0.582 s (1.12x; 1.09x on Warp's frames), the fast
    update inside its scan 3.34 -> 2.77 ms (1.21x), a 20-run cell 1.01x. Stride-1 convs (the
    `paper` and `authors` presets) have nothing to pack here: conv_pack packs those."""
    compute_dtype: Literal["auto", "float32", "bfloat16"] = "auto"
    """Arithmetic of the conv encoder f and decoder g: 'float32' or 'bfloat16' (parameters, the
    dense heads, every loss and Adam stay float32; only the convs' inputs and outputs are cast).
    'auto' (default): bfloat16 on a GPU, float32 elsewhere (networks.conv_settings). Taken
    because bf16's learning curve matched fp32's over the same 5 seeds (authors reach pixels,
    dense, unpacked, on an H200, 350 episodes in which neither curve climbs: success +0.009, 95%
    [-0.028, +0.047]; the one curve compared, none for `paper` or `fast`) and, packed by 2, it
    halves the update on an H100; the CPU has no fast bf16 convs. State observations have no
    convs: either value is the same run."""
    conv_form: Literal["auto", "xla", "pallas"] = "auto"
    """How the learning phase's encoder f and decoder g compute their convs: 'xla' (XLA's convs, in
    conv_s2d's forms, as every run before this field computed) or 'pallas' (every stride-1 conv a
    Pallas kernel of shifted matmuls, networks.pallas_conv; strided ones as conv_s2d's stride-1
    convs; the decoder's output conv on its last hidden conv's packed map): the same network and
    parameters, the same values and gradients to float rounding (tests/test_networks.py). Under vmap
    over runs XLA computes each run's convs as grouped convs, which cuDNN runs slowly; Pallas's
    kernels batch the runs without them. 'auto' (default): 'pallas' on a GPU for a strided encoder
    that learns every step (the `fast` preset) where several runs share a device's program, whose
    pixel runs then share one vmap (TrainConfig.seed_axis 'auto'), else 'xla'
    (networks.conv_form_setting; the runner names the form a run's program resolves to in
    run_info.json). Measured on an H200 (2026-12-24, Warp's frames, bf16): an episode of 5 fast
    reach pixel seeds took 2.27-2.80 s under map with XLA's convs (the defaults before), 2.25
    under map in Pallas's form, 5.91 under vmap with XLA's and 1.46-1.50 under vmap in Pallas's
    (1.55-1.88x, three processes); one seed alone 0.1075 s a 10-step episode in Pallas's form
    against 0.1014 in XLA's (1.06x slower: so one run alone gets 'xla'); on an H100, 5 seeds
    2.16 s under map with XLA's, 1.63 under vmap in Pallas's.
    Stride-1 encoders (`paper`, `authors`) keep XLA's: untimed in Pallas's form."""
    act_conv_form: Literal["auto", "encoder", "xla", "s2d", "im2col", "pallas", "padded"] = "auto"
    """How the acting step's encoder computes its convs (networks.CONV_FORMS, or 'encoder': the
    learning phase's own form, conv_form's or conv_s2d's, as every run before this field acted): the
    same network and parameters, the same values to float rounding. Under vmap over runs (a GPU's
    seed axis for pixels: 'vmap' or 'split'), XLA computes each run's convs as grouped convs, around
    which cuDNN adds layout transforms; 'pallas' and 'im2col' batch the runs' convs without them.
    'auto' (default): 'pallas' on a GPU for a stride-1 encoder (the `authors` and `paper` presets),
    else 'encoder' (networks.act_form_setting). Measured on the authors preset only, the acting step
    of 20 reach pixel runs (vmap, the GPU defaults, OpenGL frames), each form in one process: on an
    H100 (2026-12-24) XLA's 6.54 ms a step (6.78 timed again last), im2col's 6.01, Pallas's 5.71
    (BENCHMARKS.md); on an H200 5.42 / 5.06 / 4.59, and on Warp's frames (another H200, that
    afternoon) 1.60 -> 1.39 ms against the learning encoder's form. The paper preset's acting
    compiled and ran in Pallas's form there, untimed against the other forms; strided encoders keep
    their own. The CPU acts with XLA's convs."""
    phase_inputs: Literal["auto", "batched", "in_steps"] = "auto"
    """Where a learning phase whose steps each sample their own minibatch (reuse_minibatch False)
    computes what its steps read at the phase's fixed parameters: the critic's targets y (with
    target_update 'per_phase' the targets move only after the phase) and the model's latents
    phi_s, phi_s' (the encoder is fixed once the actor-critic steps are done). 'in_steps': inside
    each step, one minibatch at a time (as every run before this field computed). 'batched': for
    all the phase's steps at once before them, up to PHASE_CHUNK_IMAGES images a batch (lax.map's
    batch_size): the same values to float rounding, in a few large encoder passes instead of one
    or two small ones a step. 'auto' (default): 'batched' on a GPU, else 'in_steps'
    (train.phase_inputs_setting). The authors' one-minibatch phases compute them once already:
    the same either way. Measured on an H100 (2026-12-24, each arm one process): 5 fast reach
    pixel seeds 0.366 s a 10-step episode either way, the fast reach pixel cell 1.285 either way,
    the paper reach pixel cell 13.72 s against 13.96 in steps, its state cell 0.157 against
    0.164: 3-6% fewer kernels, and at most the card's run-to-run spread faster."""

    def __post_init__(self) -> None:
        _check_choices(self)
        _check(
            self.conv_pack == "auto" or (type(self.conv_pack) is int and self.conv_pack >= 1),
            f"conv_pack must be 'auto' or an int >= 1, got {self.conv_pack!r}",
        )
        _check(
            type(self.conv_s2d) is bool or self.conv_s2d == "auto",
            f"conv_s2d must be True, False or 'auto', got {self.conv_s2d!r}",
        )
        _check(0.0 <= self.gamma <= 1.0, f"gamma must be in [0, 1], got {self.gamma}")
        _check(0.0 < self.tau <= 1.0, f"tau must be in (0, 1], got {self.tau}")
        _check(self.batch_size >= 1, f"batch_size must be >= 1, got {self.batch_size}")
        _check(self.updates_per_step >= 0, "updates_per_step must be >= 0")
        _check(
            self.actor_updates is None or self.actor_updates >= 0,
            f"actor_updates must be None or >= 0, got {self.actor_updates}",
        )
        _check(
            self.replay_capacity >= self.batch_size,
            f"replay_capacity ({self.replay_capacity}) must hold one batch ({self.batch_size})",
        )
        _check(self.warmup_steps >= 1, "warmup_steps must be >= 1")
        _check(
            len(self.conv_features) == len(self.conv_strides),
            "conv_features and conv_strides must have the same length",
        )
        _check(self.latent_dim >= 1, "latent_dim must be >= 1")
        _check(self.noise_std >= 0.0, "noise_std must be >= 0")


@dataclasses.dataclass(frozen=True)
class CMCConfig:
    enabled: bool = True
    """CMC on: the planner, the latent model P_hat, R_hat and its learning progress LP run beside
    the actor-critic, LP switches between planner and actor, r^int joins the reward (Algorithm
    1). Off: the model-free actor-critic of AgentConfig.actor alone (the paper's baselines)."""
    model_hidden: int = 64
    """Hidden tanh units of the latent dynamics model (P_hat, R_hat share this layer)."""
    model_heads: Literal["linear", "bounded"] = "linear"
    """Output layers of P_hat and R_hat: 'linear' (the paper: "two output layers ... with 32 and 1
    linear units") or 'bounded' (the authors' networks.py: sigmoid for P_hat, tanh for R_hat)."""
    lr_model: float = 1e-3
    """Adam learning rate of the dynamics model (theta^P_hat, theta^R_hat)."""
    model_updates_per_step: int = 10
    """Dynamics-model optimisation steps per learning phase (see AgentConfig.learn_every; the
    paper: 10 per time step; the authors' code: 10 after each episode)."""
    horizon: int = 3
    """H: planning horizon of the model-based planner."""
    plan_iters: int = 10
    """K: gradient steps of plan optimisation (eq. 5)."""
    plan_lr: float = 0.1
    """alpha_plan: update rate of the planner's gradient descent (eq. 5; the paper gives no value,
    "determined empirically"), a step in `plan_units`: the same plan takes alpha / s^2 in the
    normalised box when the planner works in units s times larger (planner.py)."""
    plan_units: Literal["env", "normalised"] = "env"
    """Units of the actions the planner optimises and the latent model takes as input: 'env', the
    units sent to the environment, the normalised action times max_step_deg (the paper: "The
    actor's scaled output is multiplied by a maximum step of 20 units before being sent to the
    model-based planner or the environment"), or 'normalised', the actor's box [-1, 1] (the
    authors' cmc.py; what we did before 2026-12-15)."""
    plan_loss: Literal["return", "per_step"] = "return"
    """'return': L_plan = (R* - sum_h r_hat_h)^2 (eq. 4). 'per_step': 1/2 sum_h (R* - r_hat_h)^2
    (the authors' cmc.py `mpc`, with R* = 1)."""
    plan_clip: bool = True
    """Clip every plan iterate to the action box (projected gradient descent; ours). The authors'
    planner does not clip (the env's action is clipped after the noise either way)."""
    plan_unroll: bool | Literal["auto"] = "auto"
    """Write the planner's H-step unrolls and K gradient steps out as straight-line code instead
    of loops (cmc/planner.py): the same plan to float rounding in fewer, larger kernels, for a
    GPU's launch-bound acting step; compile time grows with H x K. 'auto' (default): unrolled on
    a GPU, loops elsewhere (planner.resolve_unroll). H100, 20 authors reach pixel runs, the same
    run: the action choice 0.699 -> 0.271 ms a step, the whole acting step 8.26 -> 7.15 ms
    (OpenGL frames) and 2.62 -> 1.93 ms (Warp frames) (BENCHMARKS.md, 2026-12-23)."""
    r_star: float = 1.0
    """R*: the target return of L_plan = (R* - sum_h r_hat_h)^2 (eq. 4)."""
    sigma: int = 40
    """sigma: window of the moving-average prediction error <e^prd_t> (eq. before eq. 10)."""
    window: int = 20
    """W: lag of learning progress LP_t = <e^prd_{t-W}> - <e^prd_t> (eq. 10)."""
    decay: float = 0.1
    """D: decay constant of the intrinsic reward, r_t = r^ext_t + r^int_t / (1 + D t) (eq. 11)."""
    decay_clock: Literal["episode_step", "global_step"] = "episode_step"
    """Which t eq. 11 uses: 'episode_step' (Algorithm 1's loop index, 1..T) or 'global_step'."""
    lp_init: float = -1.0
    """l: initial learning progress LP_0 = l < 0, so the actor acts first (Algorithm 1 line 7)."""
    prediction_error: Literal["squared", "norm"] = "squared"
    """e^prd_t: 'squared' ||P_hat - phi'||^2 + (R_hat - r)^2 (the terms of L_model, eq. 3) or
    'norm' ||P_hat - phi'|| + |R_hat - r| (the authors' cmc.py `lp`)."""
    r_int_scale: Literal["max_abs_lp", "window_max_error"] = "max_abs_lp"
    """How r^int = -LP_t is scaled to [-1, 1] (the paper says only that it is): 'max_abs_lp'
    divides by M_t = max(|LP_t|, rho M_{t-1}), rho = r_int_forget; 'window_max_error' divides by
    the largest of the W + 1 moving averages <e^prd_{t-W}> .. <e^prd_t> (the authors' cmc.py
    `lp`: LP over the max of the kept averages). Both bound |r^int| by 1 exactly."""
    r_int_forget: float = 0.999
    """rho of 'max_abs_lp': M_t = max(|LP_t|, rho M_{t-1}) forgets an old maximum with a half-life
    of ln 2 / -ln rho steps (0.999: 693 steps, ~14 episodes), so r^int stays O(0.1-1) over a long
    run. 1.0 is the running max, which never forgets: one early transient kept r^int at ~1e-3 for
    good (what we did before 2026-12-15; REPRODUCTION.md)."""

    def __post_init__(self) -> None:
        _check(
            0.0 < self.r_int_forget <= 1.0,
            f"r_int_forget must be in (0, 1], got {self.r_int_forget}",
        )
        _check(self.horizon >= 1, f"planning horizon H must be >= 1, got {self.horizon}")
        _check(self.plan_iters >= 0, f"plan_iters K must be >= 0, got {self.plan_iters}")
        _check(self.sigma >= 1, f"sigma must be >= 1, got {self.sigma}")
        # LP compares two overlapping averages; with W >= sigma they no longer share any step and
        # LP turns from a smoothed derivative into a difference of unrelated windows.
        _check(
            1 <= self.window < self.sigma,
            f"window W must satisfy 1 <= W < sigma (got W={self.window}, sigma={self.sigma})",
        )
        _check(self.decay >= 0.0, f"decay D must be >= 0, got {self.decay}")
        _check(
            self.lp_init < 0.0, f"lp_init l must be < 0 (Algorithm 1 line 7), got {self.lp_init}"
        )
        _check(self.model_updates_per_step >= 0, "model_updates_per_step must be >= 0")
        _check(
            type(self.plan_unroll) is bool or self.plan_unroll == "auto",
            f"plan_unroll must be True, False or 'auto', got {self.plan_unroll!r}",
        )
        _check_choices(self)


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    episodes: int = 10_000
    """E: number of training episodes per seed (the paper: 10K)."""
    seeds: int = 5
    """Independent seeds, run as one program (see seed_axis; the paper averages over 5)."""
    seed: int = 0
    """Base PRNG seed; seed i of a sweep uses fold_in(PRNGKey(seed), i)."""
    episodes_per_chunk: int = 10
    """Episodes run by the host loop between two logs (each episode is one jitted call)."""
    checkpoint_every: int = 100
    """Save a checkpoint every this many episodes (and at the end)."""
    keep_checkpoints: int = 2
    """Checkpoints kept on disk."""
    seed_axis: Literal["auto", "vmap", "map", "split"] = "auto"
    """How one program runs its seeds: 'vmap' (all at once), 'map' (one after another, lax.map)
    or 'split' (the acting steps under vmap, the learning phase after them under lax.map,
    runs.over_seeds: for learn_every='episode'; with learn_every='step' it is vmap).
    Under vmap each seed's conv kernels become one grouped convolution (feature_group_count =
    seeds), which XLA:CPU and cuDNN both run slower than the same convs seed by seed; state runs
    have no convs and batch well. 'auto' is what measured fastest (runs.resolve_seed_axis;
    BENCHMARKS.md): vmap for state runs, split for pixel runs that learn once per episode on a
    GPU (their acting steps batch, their learning phases keep plain convs), vmap for pixel runs
    whose convs are Pallas's (AgentConfig.conv_form: no grouped convs), map for the other pixel
    runs. The rows are the same either way (to float rounding)."""

    def __post_init__(self) -> None:
        _check_choices(self)
        _check(self.episodes >= 1, f"episodes must be >= 1, got {self.episodes}")
        _check(self.seeds >= 1, f"seeds must be >= 1, got {self.seeds}")
        _check(self.episodes_per_chunk >= 1, "episodes_per_chunk must be >= 1")
        _check(self.checkpoint_every >= 1, "checkpoint_every must be >= 1")
        _check(self.keep_checkpoints >= 1, "keep_checkpoints must be >= 1")


@dataclasses.dataclass(frozen=True)
class Config:
    env: EnvConfig = dataclasses.field(default_factory=EnvConfig)
    agent: AgentConfig = dataclasses.field(default_factory=AgentConfig)
    cmc: CMCConfig = dataclasses.field(default_factory=CMCConfig)
    train: TrainConfig = dataclasses.field(default_factory=TrainConfig)


REWARDS = choices(EnvConfig, "reward")
RENDERERS = choices(EnvConfig, "renderer")
ACTORS = choices(AgentConfig, "actor")


def shortcut_name(actor: str, cmc: bool) -> str:
    """The shortcut name of an actor rule and the CMC switch: 'ddpg', ..., 'cacla+cmc'."""
    return actor + "+cmc" if cmc else actor


ALGOS = tuple(shortcut_name(actor, cmc) for cmc in (False, True) for actor in ACTORS)
"""Shortcut names of (AgentConfig.actor, CMCConfig.enabled), the paper's four algorithms: run
directories, plot labels, `--algo` and the sweep field `agent.algo` use them."""


def algo_name(cfg: Config) -> str:
    """cfg's shortcut name (ALGOS): "cacla+cmc" for actor 'cacla' with CMC enabled."""
    return shortcut_name(cfg.agent.actor, cfg.cmc.enabled)


def algo_fields(name: str) -> dict[str, dict]:
    """The fields a shortcut name sets, as `replace` takes them: {"agent": {"actor": ...},
    "cmc": {"enabled": ...}}."""
    _check(name in ALGOS, f"unknown algo {name!r}; choose one of {ALGOS}")
    actor, _, cmc = name.partition("+")
    return {"agent": {"actor": actor}, "cmc": {"enabled": cmc == "cmc"}}


def with_algo(cfg: Config, name: str) -> Config:
    """cfg with the actor rule and the CMC switch of a shortcut name: with_algo(c, "ddpg+cmc")."""
    return replace(cfg, **algo_fields(name))


def image_shape(env: EnvConfig) -> tuple[int, int]:
    """(height, width) of the task's camera image, from its entry in the task registry."""
    _check(env.task in tasks.names(), f"task {env.task!r} has no camera image")
    return tasks.spec(env.task).image_shape


def replace(cfg: Config, **sections: dict) -> Config:
    """A copy of cfg with fields of its sections replaced: replace(c, env={"task": "grasp"})."""
    for name in sections:
        _check(name in ("env", "agent", "cmc", "train"), f"unknown config section {name!r}")
    return dataclasses.replace(
        cfg, **{k: dataclasses.replace(getattr(cfg, k), **v) for k, v in sections.items()}
    )


def plan_action_scale(cfg: Config) -> float:
    """s: a planner or latent-model action is s times the normalised one (CMCConfig.plan_units)."""
    return cfg.env.max_step_deg if cfg.cmc.plan_units == "env" else 1.0


def paper() -> Config:
    """The paper's text: every hyperparameter of its Experiments section (the dataclass defaults).

    alpha_plan (not given) is 0.1 in the planner's units, the units sent to the environment, and
    is chosen by the sensitivity study in results/REPRODUCTION.md."""
    return Config()


def authors() -> Config:
    """The authors' public code, where the paper's text is silent or the code shows what was run.

    Sources: the first author's mbhafez/Imagination-Arbitration (IA: networks.py, im2c.py,
    parameters.py; the follow-up paper's NICO grasp, same architecture) and the Keras `class CMC`
    of SynecFD/Master-Thesis-CMC's first commit (TH: cmc.py, networks.py, parameters.py).
      schedule      one learning phase after each episode, on ONE minibatch of (up to) 256:
                    autoencoder + critic 5 steps, actor 15 steps, world model 10 steps, targets
                    once (TH cmc.py `replay`, IA im2c.py); no warm-up: the first phase follows the
                    first episode (a phase before 256 transitions exist samples them with
                    replacement: our batches have a fixed shape)
      networks      conv 16, 8, 4 (3x3, stride 1, SAME, ReLU) -> dense 32 ReLU; decoder dense to
                    HxWx4, conv 4, 8, 16, conv 3 sigmoid; critic dense 20 ReLU; actor dense 20
                    tanh -> tanh; world model dense 20 tanh -> 32 sigmoid + 1 tanh (IA networks.py)
      CACLA         A_hat = y - Q(s, a) (the TD error at the stored action), the actor fit on the
                    positive samples only (TH cmc.py `replay`); their target actor is fed the
                    current state's latent, a slip we do not copy
      noise         std 1.0 of the normalised action (20 degrees), on the planner's action too,
                    then clipped (IA im2c.py, TH cmc.py `act`)
      planner       1/2 sum_h (1 - r_hat_h)^2, K = 10 plain gradient steps of lr 0.01 on
                    normalised actions, no clipping, H = 3 (TH cmc.py `mpc`)
      curiosity     e = ||P_hat - phi'|| + |R_hat - r|; LP = (<e_{t-19}> - <e_t>) / max of the 20
                    kept averages, so W = 19 here gives their lag; t of eq. 11 the global step
                    count (TH cmc.py `lp`, `learn`)
    Where the two disagree the paper's text breaks the tie: tau 1e-3 (TH; IA 1e-6), actor lr
    1e-4 (IA; TH 1e-3), replay 100K (IA; TH 12.5K), lambda_rec 0.1 (TH; IA 1:1). The planner's lr
    (paper silent) is TH's 0.01, the CMC implementation (IA's 0.001 is the follow-up's planner).
    Left as ours: goals (IA cycles through 50 stored positions), DDPG's actor (IA's DDPG update
    is zero by integer division), LP_0 and the first sigma + W steps (curiosity.py).
    """
    return Config(
        agent=AgentConfig(
            learn_every="episode",
            updates_per_step=5,
            actor_updates=15,
            reuse_minibatch=True,
            target_update="per_phase",
            warmup_steps=1,
            conv_features=(16, 8, 4),
            conv_strides=(1, 1, 1),
            decoder_features=(4, 8, 16),
            critic_hidden=20,
            actor_hidden=20,
            actor_activation="tanh",
            decoder_output="sigmoid",
            cacla_advantage="td_error",
            cacla_mean="positives",
            noise_std=20.0,
        ),
        cmc=CMCConfig(
            model_hidden=20,
            model_heads="bounded",
            plan_units="normalised",
            plan_loss="per_step",
            plan_clip=False,
            plan_lr=0.01,
            prediction_error="norm",
            r_int_scale="window_max_error",
            window=19,
            decay_clock="global_step",
        ),
    )


def fast() -> Config:
    """The paper's method, cheaper: stride-2 convs, 20K replay, 4 actor-critic and 3 model updates
    per step, batch 128, 2000 episodes. All of Algorithm 1 stays (switch, LP, intrinsic reward)."""
    return Config(
        agent=AgentConfig(
            batch_size=128,
            updates_per_step=4,
            replay_capacity=20_000,
            warmup_steps=500,
            conv_features=(32, 32, 32),
            conv_strides=(2, 2, 2),
            decoder_features=(32, 32, 32),
        ),
        cmc=CMCConfig(model_updates_per_step=3),
        train=TrainConfig(episodes=2000, episodes_per_chunk=20, checkpoint_every=200),
    )


def tiny(cfg: Config) -> Config:
    """cfg shrunk to run on a 2-core CPU in seconds, its method choices kept (schedule, target
    update, units, losses, scaling): how the tests run every preset."""
    a, m = cfg.agent, cfg.cmc
    return replace(
        cfg,
        env={"episode_length": 10},
        agent={
            "batch_size": 8,
            "updates_per_step": min(a.updates_per_step, 2),
            "actor_updates": None if a.actor_updates is None else min(a.actor_updates, 3),
            "replay_capacity": 200,
            "warmup_steps": min(a.warmup_steps, 8),
            "conv_features": (4, 4),
            "conv_strides": (2, 2),
            "decoder_features": (4,),
            "latent_dim": 8,
            "critic_hidden": 16,
            "actor_hidden": 16,
            "state_hidden": 16,
        },
        cmc={
            "model_hidden": 16,
            "model_updates_per_step": min(m.model_updates_per_step, 2),
            "sigma": 4,
            "window": 2,
        },
        train={"episodes": 2, "seeds": 2, "episodes_per_chunk": 1, "checkpoint_every": 1},
    )


def ci() -> Config:
    """Tiny: everything runs on a 2-core CPU in seconds (used by the tests): `tiny(paper())`."""
    # At 4 channels and batch 8 the transposed conv is the cheaper one on a CPU: 0.27 vs 0.44 s
    # per ci reach episode (BENCHMARKS.md); at fast's 32 channels it is the other way round.
    return replace(tiny(paper()), agent={"decoder_upsample": "transpose"})


PRESETS = {"paper": paper, "authors": authors, "fast": fast, "ci": ci}


def preset(name: str) -> Config:
    _check(name in PRESETS, f"unknown preset {name!r}; choose one of {tuple(PRESETS)}")
    return PRESETS[name]()
