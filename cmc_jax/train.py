"""The jitted training program: one episode of Algorithm 1 as a `lax.scan`, for ONE run.

`make_program(cfg)` builds the pieces (env, agent, latent model, planner) once and returns a
`Program` whose `init(key) -> TrainState` and `run_episode(state) -> (state, metrics)` are pure
functions of one run. How many runs step together, and on which devices, is `cmc_jax.runs`: a
sweep is one jitted program over a leading runs axis (seeds x variants), compiled once, vmapped
or lax.mapped over that axis and split over devices by `runs.episode_fn(program, n, seed_axis)`.

Each of the T steps of an episode (Algorithm 1, lines 11-26):
  phi_t = f(s_t); a_t = planner if LP_{t-1} >= 0 else mu(phi_t)     (CMC switch, line 12)
  a_t += N(0, noise)  -> env step (physics + rendering) -> r^ext_t, s_{t+1}
  e^prd_t, LP_t, r^int_t = -LP_t (scaled), r_t = r^ext_t + r^int_t / (1 + D t)   (eqs. 10, 11)
  store (s_t, a_t, r_t, r^ext_t, s_{t+1}); once the replay holds `warmup_steps` transitions,
  `updates_per_step` actor-critic updates and `model_updates_per_step` latent-model updates on
  minibatches from the replay.
Under the `authors` schedule (AgentConfig.learn_every='episode') the steps only act and store, and
one learning phase follows the episode's scan. Either way a phase is `updates_per_step`
actor-critic steps (critic only, then `actor_updates` actor steps, when that is set), the
model's `model_updates_per_step` steps, and, with target_update='per_phase', one soft target
update (Algorithm 1 line 26).

What a sweep varies is per-run data, `RunParams` in the state, not program structure: the
arithmetic hyperparameters (alpha_plan, the noise, R*, D, rho, tau, the learning rates) and, in a
`mixed` Program, the actor rule, CMC on or off and the reward setting. Runs that differ only in
them are one program over the runs axis (`init_seeds(..., run_params=...)`).

Steps after the episode ended (success / topple) are masked: the env, replay, curiosity and
learners keep their state, so an episode that ends at step k gives the learners exactly k steps
of updates. The masked steps' env, encoder and planner are still computed; their updates, like
those of warm-up steps, are skipped by a `lax.cond` under lax.map over seeds (under vmap the
cond is a select, and they are computed and dropped).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from cmc_jax import agents, envs, replay
from cmc_jax.cmc import curiosity, model, planner
from cmc_jax.config import ACTORS, ALGOS, REWARDS, AgentConfig, Config, plan_action_scale
from cmc_jax.envs import grasp

PIXELS = "pixels/view_0"

EPISODE_METRICS = (
    "env_steps",
    "return_ext",
    "success",
    "planner_fraction",
    "plan_shift",
    "plan_gain",
    "model_error",
    "lp",
    "r_int",
    "r_int_abs",
)
"""The trainer's own per-episode metrics (`_episode_metrics`), the first columns of metrics.csv;
the learners' follow them (Program.metric_names)."""


@struct.dataclass
class RunParams:
    """The per-run values of one run: what a sweep may vary without a new program (scalars:
    float32, but the actor rule's int32 and the two bool switches)."""

    plan_lr: jax.Array
    """alpha_plan (CMCConfig.plan_lr), in the planner's units."""
    noise_std: jax.Array
    """Exploration noise std in degrees (AgentConfig.noise_std)."""
    r_star: jax.Array
    """R* of L_plan (CMCConfig.r_star)."""
    decay: jax.Array
    """D of eq. 11 (CMCConfig.decay)."""
    r_int_forget: jax.Array
    """rho of the 'max_abs_lp' scaling (CMCConfig.r_int_forget)."""
    tau: jax.Array
    """tau of the soft target updates (AgentConfig.tau)."""
    lr_critic: jax.Array
    """Adam learning rate of the critic and autoencoder (AgentConfig.lr_critic)."""
    lr_actor: jax.Array
    """Adam learning rate of the actor (AgentConfig.lr_actor)."""
    lr_model: jax.Array
    """Adam learning rate of the latent model (CMCConfig.lr_model)."""
    actor_rule: jax.Array
    """int32: agents.RULE_INDEX of the run's actor rule (AgentConfig.actor: DDPG or CACLA)."""
    cmc: jax.Array
    """bool: CMC on (CMCConfig.enabled). Off: the planner is never chosen, r_int is not
    added, the latent model and LP stay at their start (the rows of a model-free run)."""
    sparse: jax.Array
    """bool: the sparse reward setting (EnvConfig.reward), else the dense one."""


SWEEPABLE = {
    "cmc.plan_lr": "plan_lr",
    "agent.noise_std": "noise_std",
    "cmc.r_star": "r_star",
    "cmc.decay": "decay",
    "cmc.r_int_forget": "r_int_forget",
    "agent.tau": "tau",
    "agent.lr_critic": "lr_critic",
    "agent.lr_actor": "lr_actor",
    "cmc.lr_model": "lr_model",
}
"""Numeric config fields (section.field) a sweep may vary inside one program -> RunParams."""
CHOICES = {
    "agent.actor": ACTORS,
    "cmc.enabled": (True, False),
    "env.reward": REWARDS,
    "agent.algo": ALGOS,
}
"""Choice fields a sweep may vary inside one program (a 'mixed' Program: both actor rules, the
CMC parts for every run, both rewards), with their values. 'agent.algo' is no field: it is the
shortcut (config.ALGOS) that sets agent.actor and cmc.enabled together."""
SEED_FIELD = "train.seed"
"""The base seed, sweepable too: it is no RunParams value but the runs' keys (runs.init_seeds),
so that tuning seeds and fresh seeds (0-4, 100-104) can run as points of one program."""


def run_params(cfg: Config) -> RunParams:
    """The RunParams that cfg gives (one run)."""
    section = {"agent": cfg.agent, "cmc": cfg.cmc}
    numeric = {
        name: jnp.asarray(getattr(section[key.split(".")[0]], key.split(".")[1]), jnp.float32)
        for key, name in SWEEPABLE.items()
    }
    return RunParams(
        **numeric,
        actor_rule=jnp.asarray(agents.RULE_INDEX[cfg.agent.actor], jnp.int32),
        cmc=jnp.asarray(cfg.cmc.enabled),
        sparse=jnp.asarray(cfg.env.reward == "sparse"),
    )


@struct.dataclass
class TrainState:
    """Everything one run needs to continue training; checkpointed whole. A model-free run
    carries the latent model's and curiosity's states too (at their start), so that every run of
    a sweep has one structure."""

    agent: agents.AgentState
    model: model.ModelState
    curiosity: curiosity.CuriosityState
    replay: replay.ReplayState
    rng: jax.Array
    """The run's key; each episode splits its keys from it."""
    episode: jax.Array
    """int32: episodes done."""
    global_step: jax.Array
    """int32: env steps taken (the decay clock of decay_clock='global_step')."""
    hp: RunParams


def _select(pred: jax.Array, new: Any, old: Any) -> Any:
    """Per-leaf where(pred, new, old): how masked steps keep their state inside a scan."""
    return jax.tree.map(lambda n, o: jnp.where(pred, n, o), new, old)


def select_env(env: envs.Env, pred: jax.Array, new: envs.State, old: envs.State) -> envs.State:
    """_select for an env state: its data through env.select_data (MuJoCo Warp's contact buffer
    is shared by all worlds, so a per-leaf where would batch it)."""
    return _select(pred, new.replace(data=None), old.replace(data=None)).replace(
        data=env.select_data(pred, new.data, old.data)
    )


def finite_or_stop(prev: envs.State, nxt: envs.State, env: envs.Env | None = None) -> envs.State:
    """A world whose step is not finite (the physics blew up: NaN or inf in qpos, qvel, the
    observation or the reward) ends its episode there as a failure, keeping its last finite
    state, so that one world's NaN never reaches the replay, the networks or the other runs of
    a sweep (one program: a NaN anywhere stopped all 20 runs of a setting). Playground ends such
    episodes the same way (done on NaN). `env`: whose select_data keeps the data (None: a
    per-leaf where, as for any env without buffers shared by its worlds)."""
    leaves = [nxt.obs, nxt.reward] + [
        getattr(nxt.data, f) for f in ("qpos", "qvel") if hasattr(nxt.data, f)
    ]
    ok = jnp.all(
        jnp.stack(
            [
                jnp.all(jnp.isfinite(x))
                for x in jax.tree.leaves(leaves)
                if jnp.issubdtype(x.dtype, jnp.floating)
            ]
        )
    )
    # Every metric (the reward terms a mixed program reads, success) falls back to the last
    # step's value, or 0 for a key the step added.
    metrics = {
        k: jnp.where(ok, v, prev.metrics.get(k, jnp.zeros_like(v))) for k, v in nxt.metrics.items()
    }
    select_data = _select if env is None else env.select_data
    return nxt.replace(
        data=select_data(ok, nxt.data, prev.data),
        obs=_select(ok, nxt.obs, prev.obs),
        reward=jnp.where(ok, nxt.reward, prev.reward),
        done=jnp.where(ok, nxt.done, jnp.ones_like(nxt.done)),
        metrics=metrics,
    )


def make_env(cfg: Config, pixels: bool | None = None, worlds: int = 1) -> envs.Env:
    """The task of cfg.env, given those of cfg.env's values that its constructor declares (a task
    with no renderer need not take a render quality); renders only when pixels are observed (or
    asked for, e.g. a video). `worlds`: how many runs step it together (Warp sizes its contact
    buffer by it)."""
    e = cfg.env
    values = {
        "reward": e.reward,
        "pixels": (e.obs == "pixels") if pixels is None else pixels,
        "episode_length": e.episode_length,
        "max_step_deg": e.max_step_deg,
        "render_quality": e.render_quality,
        "render_threads": e.render_threads,
        "renderer": e.renderer,
    }
    if e.impl == "warp":  # so that a jax env's cache key (and its traces) stay those of before
        values.update(
            impl=e.impl, worlds=worlds, warp_graph=e.warp_graph, warp_phases=e.warp_phases
        )
    elif e.impl == "mujoco":
        values.update(impl=e.impl, physics_threads=grasp.physics_threads_setting(e.physics_threads))
    takes = envs.declared(e.task)
    return _make_env(e.task, tuple((k, v) for k, v in values.items() if k in takes))


@functools.lru_cache(maxsize=8)
def _make_env(task: str, values: tuple[tuple[str, Any], ...]) -> envs.Env:
    """One env object per task and constructor values, so that the Programs of one env (runs
    that differ in agent or CMC settings) share it and its traced reset and step (env_fns)."""
    return envs.make(task, **dict(values))


@functools.lru_cache(maxsize=8)
def env_fns(env: envs.Env) -> tuple[Callable, Callable]:
    """env.reset and env.step under jax.jit, one pair per env object. The episode calls these,
    so every program of one env traces MJX's reset and step once per process, not once per
    program (ci reach state: a second program of the same env traces its episode in 0.85 s
    instead of 5.4 s, 2-core CPU, 2026-12-17). XLA inlines the calls; the compiled episode runs
    as fast as before (BENCHMARKS.md)."""
    return jax.jit(env.reset), jax.jit(env.step)


@dataclasses.dataclass(frozen=True, eq=False)
class Program:
    cfg: Config
    env: envs.Env
    agent: agents.Agent
    latent_model: model.LatentModel
    obs_key: str
    obs_spec: jax.ShapeDtypeStruct
    """Shape and dtype of the observation the agent sees (env.reset's obs[obs_key]), traced once
    when the program is made: tracing reset (MJX's forward kinematics) costs ~1 s of the 2-core
    CPU, and init and its eval_shape would otherwise trace it again each time."""
    mixed: bool = False
    """Runs differ in their actor rule, CMC switch or reward (RunParams): the program computes
    both actor losses, the CMC parts and both rewards for every run and selects by its values."""

    @property
    def with_cmc(self) -> bool:
        """Whether the program computes the planner, the model and LP (for some run)."""
        return self.cfg.cmc.enabled or self.mixed

    # -- construction --------------------------------------------------------------------------
    @functools.cached_property
    def agent_metric_names(self) -> tuple[str, ...]:
        """What the agent's update reports, in its order: the keys of `jax.eval_shape` of it on
        this program's agent state and minibatch (so a new agent brings its own columns)."""
        key = jax.random.PRNGKey(0)
        state = jax.eval_shape(self.init, key)
        batch = jax.eval_shape(
            lambda s, k: replay.sample(s.replay, k, self.cfg.agent.batch_size), state, key
        )
        return tuple(jax.eval_shape(self.agent.update, state.agent, batch, key)[1])

    @property
    def loss_names(self) -> tuple[str, ...]:
        """The learning phase's metrics: the agent's, then the latent model's."""
        return (*self.agent_metric_names, "model_loss")

    @property
    def metric_names(self) -> tuple[str, ...]:
        """run_episode's metrics in the column order of metrics.csv."""
        return (*EPISODE_METRICS, *self.loss_names)

    @property
    def action_scale(self) -> float:
        """s: the latent model and the planner see actions u = s a (config.plan_action_scale)."""
        return plan_action_scale(self.cfg)

    def init(self, key: jax.Array, hp: RunParams | None = None) -> TrainState:
        """A fresh run from key; `hp` its per-run values (default: the config's)."""
        k_agent, k_model, k_rng = jax.random.split(key, 3)
        a = self.cfg.agent
        hp = run_params(self.cfg) if hp is None else hp
        agent_state = agents.with_run_values(
            self.agent.init(k_agent), hp.lr_critic, hp.lr_actor, hp.tau
        ).replace(actor_rule=hp.actor_rule)
        return TrainState(
            agent=agent_state,
            model=model.init_state(self.latent_model, self.cfg.cmc, k_model, hp.lr_model),
            curiosity=curiosity.init(self.cfg.cmc),
            replay=replay.init(
                a.replay_capacity, self.obs_spec.shape, self.obs_spec.dtype, self.env.action_size
            ),
            rng=k_rng,
            episode=jnp.zeros((), jnp.int32),
            global_step=jnp.zeros((), jnp.int32),
            hp=hp,
        )

    # -- one step's pieces ---------------------------------------------------------------------
    def _encode1(self, params: Any, obs: jax.Array) -> jax.Array:
        return self.agent.encode_act(params, obs[None])[0]

    def _choose_action(self, state: TrainState, phi: jax.Array, key: jax.Array):
        """Algorithm 1 lines 12-19: the CMC switch, then the agent's exploration of the chosen
        action (the actor's or the planner's: line 19 perturbs either).

        Returns (action, planner chosen?, diagnostics): `plan_shift` is |a_plan - mu(phi)|_2, how
        far K gradient steps moved the actor's proposal; `plan_gain` is 1 - L_plan(a^(K)) /
        L_plan(a^(0)), the fraction of the planning loss (eq. 4) they removed. Both are computed
        whether or not the planner acts (zeros without CMC)."""
        params = state.agent.params
        actor_action = self.agent.act(params, phi[None])[0]
        if self.with_cmc:
            c = self.cfg.cmc
            plan_action, info = planner.plan(
                self.latent_model,
                state.model.params,
                lambda p: self.agent.act(params, p[None])[0],
                phi,
                horizon=c.horizon,
                iters=c.plan_iters,
                lr=state.hp.plan_lr,
                r_star=state.hp.r_star,
                action_scale=self.action_scale,
                loss=c.plan_loss,
                clip=c.plan_clip,
                unroll=c.plan_unroll,
            )
            # A run with CMC off keeps LP at l < 0 (its curiosity never updates), so this switch
            # never picks its planner.
            use_plan = state.curiosity.lp >= 0.0
            action = curiosity.select_action(state.curiosity.lp, plan_action, actor_action)
            diag = {
                "plan_shift": jnp.linalg.norm(plan_action - actor_action),
                "plan_gain": 1.0 - info.loss_final / jnp.maximum(info.loss_init, 1e-12),
            }
            if self.mixed:
                diag = {k: jnp.where(state.hp.cmc, v, 0.0) for k, v in diag.items()}
        else:
            use_plan = jnp.zeros((), bool)
            action = actor_action
            diag = {"plan_shift": jnp.zeros(()), "plan_gain": jnp.zeros(())}
        # The run's noise_std is in degrees, as configured; the agent's action box is in units
        # of the env's max step, which the trainer (not the agent) knows.
        std = state.hp.noise_std / self.cfg.env.max_step_deg
        return self.agent.explore(params, phi, action, std, key), use_plan, diag

    def _learn(self, state: TrainState, key: jax.Array) -> tuple[TrainState, dict]:
        """One learning phase: the actor-critic steps, the model's steps, the target update."""
        a, c = self.cfg.agent, self.cfg.cmc
        k_ac, k_actor, k_m, k_one = jax.random.split(key, 4)
        joint = a.actor_updates is None
        keys = {"ac": jax.random.split(k_ac, a.updates_per_step)}
        if not joint:
            keys["actor"] = jax.random.split(k_actor, a.actor_updates)
        if self.with_cmc and c.model_updates_per_step > 0:
            keys["model"] = jax.random.split(k_m, c.model_updates_per_step)
        if a.reuse_minibatch:  # one minibatch for every step of the phase (the authors')
            one = replay.sample(state.replay, k_one, a.batch_size)
            steps = {name: (k, None) for name, k in keys.items()}

            def batch(_):
                return one
        else:
            # Every step's slots, drawn at once before the steps: the ring does not change
            # during a phase, so these are the slots each step's own draw would find, and the
            # search runs once a phase instead of once a step (the paper reading's 25 draws a
            # step were 25 binary searches, each a loop of log2(capacity) steps, and 25
            # threefry calls; a paper state step on an H200: 6.94 -> 3.21 ms, BENCHMARKS.md).
            slots = jax.vmap(lambda k: replay.draw(state.replay, k, a.batch_size))(
                jnp.concatenate(list(keys.values()))
            )
            start, steps = 0, {}
            for name, k in keys.items():
                steps[name] = (k, slots[start : start + len(k)])
                start += len(k)

            def batch(s):
                return replay.gather(state.replay, s)

        # On one minibatch (the authors') what the phase's steps read of it is the same at each
        # step unless a step moves it: y while the targets wait for the phase's end; phi_s, phi_s'
        # (and y) at the encoder the critic steps left, in the actor-only steps (they move
        # theta^mu alone) and the model's steps. Each is computed once here instead of one or two
        # encoder passes a step (XLA:GPU does not hoist them out of the scans; an authors reach
        # pixel phase of 20 runs on an H100: 608 -> 308 ms, BENCHMARKS.md).
        # On a minibatch a step of its own (phase_inputs 'batched'), what the steps read at the
        # phase's fixed params is computed for all of them at once, in a few large batches: y at
        # the targets (they move after the phase), later the model's latents.
        y = inputs = None
        batched = not a.reuse_minibatch and phase_inputs_setting(a) == "batched"

        def at_once(fn, slots):
            per = max(1, PHASE_CHUNK_IMAGES // a.batch_size)  # steps a batch of images
            return jax.lax.map(lambda sl: fn(batch(sl)), slots, batch_size=per)

        ys = None  # y of each actor-critic step, or None: computed inside the step
        if a.reuse_minibatch and a.target_update == "per_phase":
            y = self.agent.critic_target(state.agent, one)
        elif batched and a.target_update == "per_phase" and a.updates_per_step > 0:
            ys = at_once(functools.partial(self.agent.critic_target, state.agent), steps["ac"][1])
        ac_update = self.agent.update if joint else self.agent.update_critic

        def ac_step(s, x):
            (k, slots), y_k = x
            return ac_update(s, batch(slots), _update_key(k), y if y_k is None else y_k)

        agent_state, ac_metrics = jax.lax.scan(ac_step, state.agent, (steps["ac"], ys))
        losses = _means(ac_metrics, self.agent_metric_names)
        if not joint:
            if a.reuse_minibatch:
                inputs = self.agent.actor_inputs(agent_state, one, None, y)
            agent_state, actor_metrics = jax.lax.scan(
                lambda s, x: self.agent.update_actor(s, batch(x[1]), _update_key(x[0]), inputs),
                agent_state,
                steps["actor"],
            )
            losses.update(_means(actor_metrics, tuple(actor_metrics)))
        if a.target_update == "per_phase":
            agent_state = self.agent.update_targets(agent_state)
        new = state.replace(agent=agent_state)
        if self.with_cmc and c.model_updates_per_step > 0:
            update_model = model.make_model_update(self.latent_model, c)
            scale = self.action_scale

            def latents(b, phi=None):
                """phi_s (unless given), phi_s' by the current encoder, stopped (DESIGN: stored
                phi go stale). Apart, not as one batch of 2n: on the 2-core CPU one batch of 256
                encoded 3x slower than two of 128 (BENCHMARKS.md; bench's `updates` times both)."""
                encode = functools.partial(self.agent.encode, agent_state.params)
                phi = encode(b.obs) if phi is None else phi
                return jax.lax.stop_gradient(phi), jax.lax.stop_gradient(encode(b.next_obs))

            fixed = pre = None
            if a.reuse_minibatch:  # with the actor steps' phi_s where they have it (same encoder)
                fixed = latents(one, None if inputs is None else inputs.phi)
            elif batched:  # every model step's, at the encoder the actor-critic steps left
                pre = at_once(latents, steps["model"][1])

            def model_step(model_state, x):
                (_, slots), pre_k = x
                b = batch(slots)
                if fixed is None:
                    phi, phi_next = latents(b) if pre_k is None else pre_k
                else:
                    phi, phi_next = fixed
                return update_model(model_state, phi, scale * b.action, phi_next, b.reward_ext)

            model_state, model_losses = jax.lax.scan(model_step, state.model, (steps["model"], pre))
            losses["model_loss"] = jnp.mean(model_losses)
            if self.mixed:  # a run with CMC off keeps its model untouched
                model_state = _select(state.hp.cmc, model_state, state.model)
                losses["model_loss"] = jnp.where(state.hp.cmc, losses["model_loss"], 0.0)
            new = new.replace(model=model_state)
        else:
            losses["model_loss"] = jnp.zeros(())
        return new, losses

    def _learn_if(self, ready: jax.Array, state: TrainState, key: jax.Array):
        """`_learn` where `ready`, else the state unchanged and losses of 0."""

        def learn(s):
            learned, losses = self._learn(s, key)
            return learned.agent, learned.model, losses

        def skip(s):  # warm-up (or a finished episode): no update, losses reported as 0
            zeros = jax.eval_shape(learn, s)[2]
            return s.agent, s.model, jax.tree.map(lambda z: jnp.zeros(z.shape, z.dtype), zeros)

        # A cond, not a where(): under lax.map (the default seed axis) `ready` is one scalar
        # per seed, so warm-up steps skip the updates instead of computing and discarding
        # them (under vmap the cond becomes that where(), as before).
        agent_state, model_state, losses = jax.lax.cond(ready, learn, skip, state)
        return state.replace(agent=agent_state, model=model_state), losses

    # -- the episode ---------------------------------------------------------------------------
    def run_episode(self, state: TrainState) -> tuple[TrainState, dict[str, jax.Array]]:
        """One episode of Algorithm 1 for one run: reset, a scan over T steps (learning in each
        where learn_every='step'), then the episode's one learning phase where 'episode'."""
        state, steps, k_phase = self.act_episode(state)
        agent, mdl, losses = self.learn_phase(state, k_phase)
        return self.end_episode(state.replace(agent=agent, model=mdl), steps, losses)

    def learn_phase(self, state: TrainState, key: jax.Array) -> tuple[Any, Any, dict]:
        """The learning phase after an episode's steps (learn_every='episode'; where 'step' it is
        nothing): the new agent and model states and the phase's losses. The replay is read, not
        written, so a lax.map of this over runs (seed_axis='split') stacks no replay copy."""
        if self.cfg.agent.learn_every == "step":
            return state.agent, state.model, {}
        ready = replay.num_transitions(state.replay) >= self.cfg.agent.warmup_steps
        learned, losses = self._learn_if(ready, state, key)
        return learned.agent, learned.model, losses

    def end_episode(
        self, state: TrainState, steps: dict[str, jax.Array], losses: dict[str, jax.Array]
    ) -> tuple[TrainState, dict[str, jax.Array]]:
        """The episode's row from its steps' outputs (and the phase's losses), episode + 1."""
        if self.cfg.agent.learn_every == "step":
            losses = {k: _masked_mean(steps[k], steps["learned"]) for k in self.loss_names}
        return state.replace(episode=state.episode + 1), {**_episode_metrics(steps), **losses}

    def act_episode(self, state: TrainState) -> tuple[TrainState, dict[str, jax.Array], jax.Array]:
        """An episode's reset and T steps (with their updates where learn_every='step'): the state
        after them, the steps' outputs, and the key of the learning phase that follows."""
        cfg = self.cfg
        per_step = cfg.agent.learn_every == "step"
        rng, k_reset, k_steps, k_phase = jax.random.split(state.rng, 4)
        env_reset, env_step = env_fns(self.env)
        env_state = env_reset(k_reset)
        state = state.replace(
            rng=rng, replay=replay.start_episode(state.replay, env_state.obs[self.obs_key])
        )
        lp_init = jnp.asarray(cfg.cmc.lp_init, jnp.float32)

        def step(carry, xs):
            state, env_state, alive = carry
            t, key = xs
            k_act, k_learn = jax.random.split(key)
            obs = env_state.obs[self.obs_key]
            phi = self._encode1(state.agent.params, obs)
            action, use_plan, plan_diag = self._choose_action(state, phi, k_act)
            next_env = finite_or_stop(env_state, env_step(env_state, action), self.env)
            next_obs = next_env.obs[self.obs_key]
            r_ext = next_env.reward
            if self.mixed and "reward/sparse" in next_env.metrics:
                m = next_env.metrics
                r_ext = jnp.where(state.hp.sparse, m["reward/sparse"], m["reward/dense"])
            # Terminal (no bootstrap) on success or topple; a time-limit truncation bootstraps.
            truncated = next_env.info.get("truncation", jnp.zeros(()))
            discount = 1.0 - next_env.done * (1.0 - truncated)

            if self.with_cmc:
                phi_next = self._encode1(state.agent.params, next_obs)
                e_prd = model.prediction_error(
                    self.latent_model,
                    state.model.params,
                    phi,
                    self.action_scale * action,
                    phi_next,
                    r_ext,
                    cfg.cmc.prediction_error,
                )
                cur, lp, r_int = curiosity.update(
                    state.curiosity, e_prd, cfg.cmc, state.hp.r_int_forget
                )
                t_decay = curiosity.decay_time(t + 1, state.global_step + 1, cfg.cmc)
                reward = curiosity.total_reward(r_ext, r_int, t_decay, state.hp.decay)
                if self.mixed:  # CMC off: what a model-free run computes (the else below)
                    on = state.hp.cmc
                    cur = _select(on, cur, state.curiosity)
                    lp, e_prd = jnp.where(on, lp, lp_init), jnp.where(on, e_prd, 0.0)
                    r_int, reward = jnp.where(on, r_int, 0.0), jnp.where(on, reward, r_ext)
            else:
                cur, lp, e_prd = state.curiosity, lp_init, jnp.zeros(())
                r_int, reward = jnp.zeros(()), r_ext

            # The replay is masked slot by slot inside `add`; a where() over the whole state
            # would copy the ring (GBs at paper size) every step.
            stored = state.replace(
                curiosity=_select(alive, cur, state.curiosity),
                replay=replay.add(
                    state.replay, next_obs, action, reward, r_ext, discount, mask=alive
                ),
                global_step=state.global_step + alive.astype(jnp.int32),
            )
            if per_step:
                ready = alive & (replay.num_transitions(stored.replay) >= cfg.agent.warmup_steps)
                new_state, losses = self._learn_if(ready, stored, k_learn)
            else:  # the episode's one phase follows the scan
                ready, new_state, losses = jnp.zeros((), bool), stored, {}
            new_env = select_env(self.env, alive, next_env, env_state)
            out = {
                "alive": alive,
                "learned": ready,
                "r_ext": r_ext,
                "success": next_env.metrics["success"],
                "planner": use_plan,
                **plan_diag,
                "model_error": e_prd,
                "lp": lp,
                "r_int": r_int,
                **losses,
            }
            return (new_state, new_env, alive & (next_env.done < 0.5)), out

        ts = jnp.arange(cfg.env.episode_length)
        keys = jax.random.split(k_steps, cfg.env.episode_length)
        (state, _, _), steps = jax.lax.scan(
            step, (state, env_state, jnp.ones((), bool)), (ts, keys)
        )
        return state, steps, k_phase


PHASE_CHUNK_IMAGES = 512
"""AgentConfig.phase_inputs 'batched': the most minibatch rows one batch of a phase's inputs
encodes (4 of the fast preset's 128 a batch, 2 of the paper's 256), so that the paper's 15
actor-critic steps a phase never encode their 3,840 next frames in one pass."""


def phase_inputs_setting(cfg: AgentConfig, backend: str | None = None) -> str:
    """AgentConfig.phase_inputs on `backend` (default: JAX's), 'auto' resolved: 'batched' on a GPU
    (3-6% fewer kernels; on an H100 the fast rows took the same time and the paper cells
    1.02-1.04x less, BENCHMARKS.md); 'in_steps' on a CPU, where one encoder batch of 256 ran 3x
    slower than two of 128."""
    if cfg.phase_inputs != "auto":
        return cfg.phase_inputs
    return "batched" if (backend or jax.default_backend()) == "gpu" else "in_steps"


def _masked_mean(x: jax.Array, mask: jax.Array) -> jax.Array:
    """Mean over masked-in steps; a NaN there propagates (the host's NaN guard reports it)."""
    return jnp.sum(jnp.where(mask, x, 0.0)) / jnp.maximum(jnp.sum(mask), 1)


def _update_key(key: jax.Array) -> jax.Array:
    """The agent update's key, folded off the key its minibatch is drawn with: the minibatch
    draws stay the ones of before the updates took a key."""
    return jax.random.fold_in(key, 1)


def _means(metrics: dict[str, jax.Array], names: tuple[str, ...]) -> dict[str, jax.Array]:
    """Means over a scan's steps of the named metrics; 0 for a scan of no steps (or a name the
    steps did not report: the critic-only steps have no actor loss)."""
    return {
        k: jnp.mean(metrics[k]) if k in metrics and metrics[k].size else jnp.zeros(())
        for k in names
    }


def _episode_metrics(s: dict[str, jax.Array]) -> dict[str, jax.Array]:
    alive = s["alive"]
    steps = jnp.sum(alive)
    out = {
        "env_steps": steps.astype(jnp.float32),
        "return_ext": jnp.sum(jnp.where(alive, s["r_ext"], 0.0)),
        "success": jnp.max(jnp.where(alive, s["success"], 0.0)),
        "planner_fraction": jnp.sum(alive & s["planner"]) / jnp.maximum(steps, 1),
        "plan_shift": _masked_mean(s["plan_shift"], alive),
        "plan_gain": _masked_mean(s["plan_gain"], alive),
        "model_error": _masked_mean(s["model_error"], alive),
        "lp": _masked_mean(s["lp"], alive),
        "r_int": _masked_mean(s["r_int"], alive),
        "r_int_abs": _masked_mean(jnp.abs(s["r_int"]), alive),
    }
    return out


def make_program(cfg: Config, mixed: bool = False, worlds: int = 1) -> Program:
    """The program of cfg. Only env, agent and cmc settings shape it, so runs that differ in their
    train settings (episodes, seeds, ...) share one Program and its compiled episode. `mixed`:
    runs may differ in actor rule, CMC and reward too (Program.mixed). `worlds`: the most runs
    one vmap steps together (with env.impl 'warp' only; see make_env). pallas_conv's module
    settings (read when its kernels are traced) are part of the cache's key, so a process that
    changes one gets a new Program rather than the one traced before the change."""
    w = worlds if cfg.env.impl == "warp" else 1
    return _make_program(cfg.env, cfg.agent, cfg.cmc, mixed, w, _kernel_settings())


def _kernel_settings() -> tuple:
    """pallas_conv's tracing settings, as (name, value) pairs."""
    from cmc_jax import pallas_conv  # (networks imports it only for Pallas's form)

    return tuple(pallas_conv.settings().items())


@functools.lru_cache(maxsize=8)
def _make_program(env_cfg, agent_cfg, cmc_cfg, mixed=False, worlds=1, settings=None) -> Program:
    del settings  # the cache's key only
    cfg = Config(env=env_cfg, agent=agent_cfg, cmc=cmc_cfg)
    env = make_env(cfg, worlds=worlds)
    obs_key = PIXELS if cfg.env.obs == "pixels" else "state"
    # Through the jitted reset: the episodes' reset reuses this trace.
    obs_spec = jax.eval_shape(env_fns(env)[0], jax.random.PRNGKey(0)).obs[obs_key]
    make = agents.make_mixed_agent if mixed else agents.make_agent
    agent = make(cfg.agent, tuple(obs_spec.shape), obs_spec.dtype, env.action_size)
    latent = model.make_model(cfg.cmc, cfg.agent.latent_dim, env.action_size)
    return Program(
        cfg=cfg,
        env=env,
        agent=agent,
        latent_model=latent,
        obs_key=obs_key,
        obs_spec=obs_spec,
        mixed=mixed,
    )


def clear_program_cache() -> None:
    """Forget the cached Programs, envs and their jitted reset and step (tests that patch them)."""
    _make_program.cache_clear()
    _make_env.cache_clear()
    env_fns.cache_clear()
