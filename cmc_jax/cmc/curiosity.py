"""Learning progress, intrinsic reward and the CMC switch (paper Sec. IV-B, IV-C, Algorithm 1).

Per environment step t the caller computes the model's prediction error e^prd_t on the transition
just observed (`model.prediction_error`, before the model trains on it: Algorithm 1 lines 21-25) and
calls `update`, which keeps
  <e^prd_t> = (1/sigma) sum_{i=t-sigma+1}^{t} e^prd_i          (moving average, eq. 9)
  LP_t      = <e^prd_{t-W}> - <e^prd_t>                       (learning progress, eq. 10)
  r^int_t   = -LP_t, scaled to [-1, 1]                        (Algorithm 1 line 22)
over one global stream of errors that continues across episodes. The critic is trained on
r_t = r^ext_t + r^int_t / (1 + D t) (eq. 11, `total_reward`), and the next step's controller is
chosen from the sign of LP_t (`select_action`, Algorithm 1 line 12).

Decisions where the paper is silent:
  * Not enough history: LP_t needs sigma + W errors. Until then LP_t stays at its initial value
    l < 0 (Algorithm 1 line 7), so the actor keeps acting, and r^int_t = 0.
  * Scaling to [-1, 1] (cfg.r_int_scale), both exact bounds that keep the sign:
    'max_abs_lp': r^int_t = -LP_t / M_t with M_t = max(|LP_t|, rho M_{t-1}) over the valid LPs
    (LP_t itself included), rho = cfg.r_int_forget; r^int_t = 0 while M_t is still 0. rho = 1 is
    the running maximum, which never forgets: one early transient kept r^int at ~1e-3 for the
    rest of a run. rho < 1 forgets it with a half-life of ln 2 / -ln rho steps, so r^int stays
    O(0.1-1). 'window_max_error' (the authors' cmc.py): r^int_t = -LP_t / max_{0<=k<=W}
    <e^prd_{t-k}>, the largest of the moving averages that LP's window spans; since errors are
    >= 0, |LP_t| <= that maximum. It measures progress relative to the error's size, so it does
    not fade as the model's error shrinks.

Everything is for one seed; `jax.vmap` the functions over a leading seed axis.
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
from flax import struct

from cmc_jax.config import CMCConfig


@struct.dataclass
class CuriosityState:
    """LP bookkeeping of one seed."""

    errors: jax.Array
    """[sigma + W] ring buffer of the latest e^prd; error n (0-based) sits at n % (sigma + W)."""
    count: jax.Array
    """int32 []: errors pushed so far (t of the global stream after the push)."""
    lp: jax.Array
    """float32 []: LP_t of the latest step, l (cfg.lp_init) until sigma + W errors exist."""
    lp_abs_max: jax.Array
    """float32 []: M_t, max |LP_s| over the valid LPs so far (forgotten at rate cfg.r_int_forget),
    the scale of r^int (0 before any)."""


def init(cfg: CMCConfig) -> CuriosityState:
    """LP_0 = l < 0 (Algorithm 1 line 7), an empty error stream."""
    return CuriosityState(
        errors=jnp.zeros(cfg.sigma + cfg.window, jnp.float32),
        count=jnp.zeros((), jnp.int32),
        lp=jnp.asarray(cfg.lp_init, jnp.float32),
        lp_abs_max=jnp.zeros((), jnp.float32),
    )


def moving_average(state: CuriosityState, cfg: CMCConfig, lag: int = 0) -> jax.Array:
    """<e^prd_{t-lag}> (eq. 9) for the latest t, 0 <= lag <= W.

    While fewer than sigma errors precede t - lag, this is the mean of those that exist (0 if
    none): useful for logging early on, never used for LP before its window is full.
    """
    capacity = cfg.sigma + cfg.window
    if not 0 <= lag <= cfg.window:
        raise ValueError(f"lag must be in [0, W={cfg.window}], got {lag}")
    newest = state.count - 1 - lag
    steps = newest - jnp.arange(cfg.sigma)
    valid = steps >= 0
    values = jnp.where(valid, state.errors[steps % capacity], 0.0)
    return jnp.sum(values) / jnp.maximum(jnp.sum(valid), 1)


def update(
    state: CuriosityState,
    e_prd: jax.Array,
    cfg: CMCConfig,
    forget: float | jax.Array | None = None,
) -> tuple[CuriosityState, jax.Array, jax.Array]:
    """Push e^prd_t and return (state, LP_t (eq. 10), r^int_t in [-1, 1]).

    LP_t = <e^prd_{t-W}> - <e^prd_t> once sigma + W errors exist, else l; see the module docstring
    for the scaling of r^int_t = -LP_t. `forget` is rho of 'max_abs_lp' (default
    cfg.r_int_forget; a traced per-run value in a sweep).
    """
    rho = cfg.r_int_forget if forget is None else forget
    chex.assert_rank(e_prd, 0)
    capacity = cfg.sigma + cfg.window
    state = state.replace(
        errors=state.errors.at[state.count % capacity].set(e_prd.astype(jnp.float32)),
        count=state.count + 1,
    )
    ready = state.count >= capacity
    lp_t = jnp.where(
        ready,
        moving_average(state, cfg, lag=cfg.window) - moving_average(state, cfg),
        jnp.asarray(cfg.lp_init, jnp.float32),
    )
    if cfg.r_int_scale == "max_abs_lp":
        scale = jnp.where(ready, jnp.maximum(rho * state.lp_abs_max, jnp.abs(lp_t)), 0.0)
        lp_abs_max = jnp.where(ready, scale, state.lp_abs_max)
    elif cfg.r_int_scale == "window_max_error":
        averages = jnp.stack([moving_average(state, cfg, lag=k) for k in range(cfg.window + 1)])
        scale = jnp.where(ready, jnp.max(averages), 0.0)
        lp_abs_max = state.lp_abs_max
    else:
        raise ValueError(f"unknown r_int_scale {cfg.r_int_scale!r}")
    r_int_t = jnp.where(scale > 0, -lp_t / jnp.where(scale > 0, scale, 1.0), 0.0)
    return state.replace(lp=lp_t, lp_abs_max=lp_abs_max), lp_t, r_int_t


def decay_time(episode_step: jax.Array, global_step: jax.Array, cfg: CMCConfig) -> jax.Array:
    """The t of eq. 11 chosen by cfg.decay_clock.

    'episode_step': Algorithm 1's loop index t = 1..T, so the intrinsic reward is annealed within
    every episode and comes back at its start. 'global_step': environment steps since training
    began, counting the current one (1 on the very first step), so it anneals over the whole run.
    Both arguments are 1-based; the caller passes both and this picks one.
    """
    return episode_step if cfg.decay_clock == "episode_step" else global_step


def total_reward(
    r_ext: jax.Array, r_int: jax.Array, t: jax.Array, decay: float | jax.Array
) -> jax.Array:
    """r_t = r^ext_t + r^int_t / (1 + D t) (eq. 11); t from `decay_time`, D = cfg.decay."""
    return r_ext + r_int / (1.0 + decay * t)


def select_action(
    lp_prev: jax.Array, planner_action: jax.Array, actor_action: jax.Array
) -> jax.Array:
    """The CMC switch (Algorithm 1 line 12): the planner's action when LP_{t-1} >= 0, else the
    actor's. One example: lp_prev [] and two actions [action_size]."""
    chex.assert_rank([lp_prev, planner_action, actor_action], [0, 1, 1])
    chex.assert_equal_shape([planner_action, actor_action])
    return jnp.where(lp_prev >= 0, planner_action, actor_action)
