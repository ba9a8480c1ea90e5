"""Configuration: frozen dataclasses with the paper's defaults, and the three presets.

Every field's docstring names the paper's symbol where there is one (Hafez et al., "Curious
Meta-Controller", Experiments section). Values that follow from others (image shape of a task,
action scale in radians, ...) are computed by functions, never written back into a config.

Presets:
  paper() -- every hyperparameter of the paper's Experiments section.
  fast()  -- the same method (all of Algorithm 1, same losses and switch), made cheap enough for a
             single GPU command: strided convolutions, smaller replay and fewer updates per step.
  ci()    -- tiny networks and episodes so the whole test-suite runs on a 2-core CPU.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

TASKS = ("reach", "grasp")
PLAYGROUND_PREFIX = "playground:"
"""Prefix of MuJoCo Playground task names, "playground:<EnvName>" (envs/playground_adapter.py)."""
ALGOS = ("ddpg", "cacla", "ddpg+cmc", "cacla+cmc")
REWARDS = ("dense", "sparse")
OBS_MODES = ("pixels", "state")
COMPUTE_DTYPES = ("float32", "bfloat16")
DECODER_UPSAMPLES = ("transpose", "repeat")
SEED_AXES = ("auto", "vmap", "map")

# Image size (height, width) of each task's camera, as in the paper: 84x84 for reach, 64x32
# (width 64, height 32) for grasp.
TASK_IMAGE_SHAPE = {"reach": (84, 84), "grasp": (32, 64)}


def is_playground_task(task: str) -> bool:
    return task.startswith(PLAYGROUND_PREFIX) and len(task) > len(PLAYGROUND_PREFIX)


class ConfigError(ValueError):
    """A configuration value that the method cannot run with."""


def _check(cond: bool, msg: str) -> None:
    if not cond:
        raise ConfigError(msg)


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    task: str = "reach"
    """'reach' (3-DoF arm, Sec. V-A), 'grasp' (NICO-like hand, Sec. V-B), 'playground:<EnvName>'."""
    reward: str = "sparse"
    """Reward setting: 'dense' (+1 success else -||c^t - c^g||) or 'sparse' (+1 success else 0)."""
    obs: str = "pixels"
    """'pixels' (the paper: RGB image s_t) or 'state' (low-dimensional state, for baselines)."""
    episode_length: int = 50
    """T: maximum steps per episode (the paper runs 50 steps per episode)."""
    max_step_deg: float = 20.0
    """Maximum step: the actor's tanh output in [-1, 1] is multiplied by this many degrees."""
    render_quality: str = "fast"
    """'fast' (no shadows: ~10x cheaper under Mesa's CPU rasterizer) or 'high' (shadow map)."""

    def __post_init__(self) -> None:
        # Playground names are checked against its registry when the env is built: importing it
        # here would make every config pay for importing Brax and Playground.
        _check(
            self.task in TASKS or is_playground_task(self.task),
            f"unknown task {self.task!r}; choose one of {TASKS} or "
            f"'{PLAYGROUND_PREFIX}<EnvName>' (a MuJoCo Playground env)",
        )
        _check(
            not (is_playground_task(self.task) and self.obs == "pixels"),
            f"task {self.task!r} offers state observations only: pass --obs state",
        )
        _check(self.reward in REWARDS, f"unknown reward {self.reward!r}; choose one of {REWARDS}")
        _check(self.obs in OBS_MODES, f"unknown obs {self.obs!r}; choose one of {OBS_MODES}")
        _check(
            self.episode_length >= 1, f"episode_length T must be >= 1, got {self.episode_length}"
        )
        _check(self.max_step_deg > 0, f"max_step_deg must be > 0, got {self.max_step_deg}")
        _check(self.render_quality in ("fast", "high"), "render_quality must be 'fast' or 'high'")


@dataclasses.dataclass(frozen=True)
class AgentConfig:
    algo: str = "cacla+cmc"
    """'ddpg', 'cacla' (model-free only) or 'ddpg+cmc', 'cacla+cmc' (Algorithm 1)."""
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
    updates_per_step: int = 15
    """Actor-critic optimisation steps per environment step."""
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
    """Hidden units of the actor mu(phi) (2 dense layers: ReLU hidden, tanh output)."""
    state_hidden: int = 64
    """Hidden units of the state encoder used when obs='state' (replaces the conv encoder)."""
    noise_std: float = 1.0
    """Std of the exploration noise N(0, sigma^2), in degrees (Algorithm 1 line 19: N(0, 1))."""
    decoder_upsample: str = "repeat"
    """How the decoder g undoes a stride: 'repeat' (nearest-neighbour upsampling, then a stride-1
    conv) or 'transpose' (a strided transposed conv). The paper does not say; 'repeat' is our
    default because the gradient of XLA's strided transposed conv is slow at fast's 32 channels:
    its update at batch 256 takes 8.5 ms instead of 9.9 ms on an H200 (4.4 vs 8.9 ms in bfloat16)
    and 195 instead of 647 ms on a 2-core CPU at batch 16 (BENCHMARKS.md). The tiny ci preset
    (4 channels) is faster with 'transpose' and uses it. Stride 1 (paper preset): no upsampling,
    both are the same network."""
    compute_dtype: str = "float32"
    """Arithmetic of the conv encoder f and decoder g: 'float32' or 'bfloat16' (parameters, the
    dense heads, every loss and Adam stay float32; only the convs' inputs and outputs are cast)."""

    def __post_init__(self) -> None:
        _check(self.algo in ALGOS, f"unknown algo {self.algo!r}; choose one of {ALGOS}")
        _check(0.0 <= self.gamma <= 1.0, f"gamma must be in [0, 1], got {self.gamma}")
        _check(0.0 < self.tau <= 1.0, f"tau must be in (0, 1], got {self.tau}")
        _check(self.batch_size >= 1, f"batch_size must be >= 1, got {self.batch_size}")
        _check(self.updates_per_step >= 0, "updates_per_step must be >= 0")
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
        _check(
            self.decoder_upsample in DECODER_UPSAMPLES,
            f"unknown decoder_upsample {self.decoder_upsample!r}; "
            f"choose one of {DECODER_UPSAMPLES}",
        )
        _check(
            self.compute_dtype in COMPUTE_DTYPES,
            f"unknown compute_dtype {self.compute_dtype!r}; choose one of {COMPUTE_DTYPES}",
        )

    @property
    def uses_cmc(self) -> bool:
        return self.algo.endswith("+cmc")

    @property
    def actor_rule(self) -> Literal["ddpg", "cacla"]:
        return "ddpg" if self.algo.startswith("ddpg") else "cacla"


@dataclasses.dataclass(frozen=True)
class CMCConfig:
    model_hidden: int = 64
    """Hidden tanh units of the latent dynamics model (P_hat, R_hat share this layer)."""
    lr_model: float = 1e-3
    """Adam learning rate of the dynamics model (theta^P_hat, theta^R_hat)."""
    model_updates_per_step: int = 10
    """Dynamics-model optimisation steps per environment step."""
    horizon: int = 3
    """H: planning horizon of the model-based planner."""
    plan_iters: int = 10
    """K: gradient steps of plan optimisation (eq. 5)."""
    plan_lr: float = 0.1
    """alpha_plan: update rate of the planner's gradient descent (not given in the paper)."""
    r_star: float = 1.0
    """R*: the target return of L_plan = (R* - sum_h r_hat_h)^2 (eq. 4)."""
    sigma: int = 40
    """sigma: window of the moving-average prediction error <e^prd_t> (eq. before eq. 10)."""
    window: int = 20
    """W: lag of learning progress LP_t = <e^prd_{t-W}> - <e^prd_t> (eq. 10)."""
    decay: float = 0.1
    """D: decay constant of the intrinsic reward, r_t = r^ext_t + r^int_t / (1 + D t) (eq. 11)."""
    decay_clock: str = "episode_step"
    """Which t eq. 11 uses: 'episode_step' (Algorithm 1's loop index, 1..T) or 'global_step'."""
    lp_init: float = -1.0
    """l: initial learning progress LP_0 = l < 0, so the actor acts first (Algorithm 1 line 7)."""
    r_int_forget: float = 1.0
    """rho: the scale of r^int = -LP_t / M_t is M_t = max(|LP_t|, rho M_{t-1}); 1.0 is the running
    max (never forgets: one early transient keeps r^int small for good); rho < 1 forgets it with a
    half-life of ln 2 / -ln rho steps. The paper does not say how it scales r^int to [-1, 1]."""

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
        _check(
            self.decay_clock in ("episode_step", "global_step"),
            "decay_clock must be 'episode_step' or 'global_step'",
        )
        _check(self.model_updates_per_step >= 0, "model_updates_per_step must be >= 0")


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
    seed_axis: str = "auto"
    """How one program runs its seeds: 'vmap' (all at once) or 'map' (one after another, lax.map).
    Under vmap each seed's conv kernels become one grouped convolution (feature_group_count =
    seeds), which XLA:CPU runs ~3x slower than the same convs seed by seed, and cuDNN on an H100
    13% slower (BENCHMARKS.md). 'auto' is what measured fastest: 'map', on both. The rows are the
    same either way (to float rounding)."""

    def __post_init__(self) -> None:
        _check(
            self.seed_axis in SEED_AXES,
            f"unknown seed_axis {self.seed_axis!r}; choose one of {SEED_AXES}",
        )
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


def image_shape(env: EnvConfig) -> tuple[int, int]:
    """(height, width) of the task's camera image."""
    _check(env.task in TASK_IMAGE_SHAPE, f"task {env.task!r} has no camera image")
    return TASK_IMAGE_SHAPE[env.task]


def replace(cfg: Config, **sections: dict) -> Config:
    """A copy of cfg with fields of its sections replaced: replace(c, env={"task": "grasp"})."""
    for name in sections:
        _check(name in ("env", "agent", "cmc", "train"), f"unknown config section {name!r}")
    return dataclasses.replace(
        cfg, **{k: dataclasses.replace(getattr(cfg, k), **v) for k, v in sections.items()}
    )


def paper() -> Config:
    """Every hyperparameter of the paper's Experiments section (the dataclass defaults)."""
    return Config()


def fast() -> Config:
    """The same method, cheaper: stride-2 convs, 20K replay, 4 actor-critic and 3 model updates per
    step, batch 128, 2000 episodes. All of Algorithm 1 stays (switch, LP, intrinsic reward)."""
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


def ci() -> Config:
    """Tiny: everything runs on a 2-core CPU in seconds (used by the tests)."""
    return Config(
        env=EnvConfig(episode_length=10),
        agent=AgentConfig(
            batch_size=8,
            updates_per_step=2,
            replay_capacity=200,
            warmup_steps=8,
            conv_features=(4, 4),
            conv_strides=(2, 2),
            decoder_features=(4,),
            # At 4 channels and batch 8 the transposed conv is the cheaper one on a CPU: 0.27
            # vs 0.44 s per ci reach episode (BENCHMARKS.md); at fast's 32 channels it is the
            # other way round.
            decoder_upsample="transpose",
            latent_dim=8,
            critic_hidden=16,
            actor_hidden=16,
            state_hidden=16,
        ),
        cmc=CMCConfig(model_hidden=16, model_updates_per_step=2, sigma=4, window=2),
        train=TrainConfig(episodes=2, seeds=2, episodes_per_chunk=1, checkpoint_every=1),
    )


PRESETS = {"paper": paper, "fast": fast, "ci": ci}


def preset(name: str) -> Config:
    _check(name in PRESETS, f"unknown preset {name!r}; choose one of {tuple(PRESETS)}")
    return PRESETS[name]()
