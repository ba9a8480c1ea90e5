"""Device-resident replay memory R of frames stored once, with episode boundaries.

Written by hand rather than with flashbax: flashbax's flat buffer pairs every two consecutive items,
also across an episode boundary (the last frame of one episode with the first of the next), and it
has no place for the terminal frame of a variable-length episode (T transitions need T + 1 frames).

Layout: a ring of `capacity` slots. Slot i holds frame s_i and the data of the transition
s_i -> s_{i+1} (action a_i, total reward r_i, extrinsic reward r^ext_i, discount d_i, and a valid
flag); the next frame of a valid slot i is in slot (i + 1) % capacity. The latest frame written
is never valid (nothing follows it yet), and each write clears the valid flag of the slot it
overwrites, so a valid slot always points at its own episode's next frame, through wrap-around too.
An episode of T steps fills T + 1 slots, so a full ring holds capacity * T / (T + 1) transitions.

Every function handles one seed; the caller vmaps over a leading seed axis. Masked writes read and
write back a single slot (never a `where` over the whole ring), so under vmap and inside a
`lax.scan` with a donated state they stay in place and cost one frame each.
"""

from __future__ import annotations

from collections.abc import Sequence

import chex
import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class Transition:
    """A minibatch (s_t, a_t, r_t, r^ext_t, d_t, s_{t+1}); d_t = 0 only on success termination."""

    obs: jax.Array
    action: jax.Array
    reward: jax.Array
    reward_ext: jax.Array
    discount: jax.Array
    next_obs: jax.Array


@struct.dataclass
class ReplayState:
    """The ring; `ptr`: the slot the next frame goes to; `count`: slots filled (<= capacity)."""

    frames: jax.Array  # [C, *obs_shape], uint8 for pixels, float32 for states
    action: jax.Array  # [C, A] float32
    reward: jax.Array  # [C] float32, r_t = r^ext_t + r^int_t / (1 + D t) (eq. 11)
    reward_ext: jax.Array  # [C] float32, r^ext_t (target of R-hat in L_model, eq. 3)
    discount: jax.Array  # [C] float32
    valid: jax.Array  # [C] bool: slot i holds a transition to slot i + 1
    ptr: jax.Array  # int32 scalar
    count: jax.Array  # int32 scalar

    @property
    def capacity(self) -> int:
        return self.valid.shape[-1]


def init(
    capacity: int, obs_shape: Sequence[int], obs_dtype: jnp.dtype, action_size: int
) -> ReplayState:
    """An empty ring of `capacity` frame slots."""
    if capacity < 2:
        raise ValueError(f"replay capacity must be >= 2 (a frame and its next), got {capacity}")
    return ReplayState(
        frames=jnp.zeros((capacity, *obs_shape), obs_dtype),
        action=jnp.zeros((capacity, action_size), jnp.float32),
        reward=jnp.zeros((capacity,), jnp.float32),
        reward_ext=jnp.zeros((capacity,), jnp.float32),
        discount=jnp.zeros((capacity,), jnp.float32),
        valid=jnp.zeros((capacity,), bool),
        ptr=jnp.zeros((), jnp.int32),
        count=jnp.zeros((), jnp.int32),
    )


def _set_slot(buf: jax.Array, i: jax.Array, value: jax.Array, mask: jax.Array) -> jax.Array:
    return buf.at[i].set(jnp.where(mask, value, buf[i]))


def _write_frame(rs: ReplayState, obs: jax.Array, mask: jax.Array) -> ReplayState:
    # The overwritten slot's old transition pointed at old data: it is no longer valid.
    i = rs.ptr
    cap = rs.capacity
    return rs.replace(
        frames=_set_slot(rs.frames, i, jnp.asarray(obs, rs.frames.dtype), mask),
        valid=_set_slot(rs.valid, i, False, mask),
        ptr=jnp.where(mask, (i + 1) % cap, i).astype(jnp.int32),
        count=jnp.where(mask, jnp.minimum(rs.count + 1, cap), rs.count).astype(jnp.int32),
    )


def start_episode(rs: ReplayState, obs: jax.Array, mask: jax.Array | bool = True) -> ReplayState:
    """Write s_0 of a new episode into the next slot; no transition leaves it yet (valid = 0)."""
    chex.assert_shape(obs, rs.frames.shape[1:])
    return _write_frame(rs, obs, jnp.asarray(mask, bool))


def add(
    rs: ReplayState,
    next_obs: jax.Array,
    action: jax.Array,
    reward: jax.Array,
    reward_ext: jax.Array,
    discount: jax.Array,
    mask: jax.Array | bool = True,
) -> ReplayState:
    """Record s_t -> s_{t+1} = next_obs from the latest frame s_t; mask=False leaves rs unchanged.

    `discount` is 0 when s_{t+1} is a success termination, 1 otherwise (truncation included).
    Call `start_episode` first: with an empty ring there is no s_t, and nothing is recorded.
    """
    chex.assert_shape(next_obs, rs.frames.shape[1:])
    chex.assert_shape(action, rs.action.shape[1:])
    mask = jnp.asarray(mask, bool) & (rs.count > 0)
    t = (rs.ptr - 1) % rs.capacity
    rs = rs.replace(
        action=_set_slot(rs.action, t, jnp.asarray(action, jnp.float32), mask),
        reward=_set_slot(rs.reward, t, jnp.asarray(reward, jnp.float32), mask),
        reward_ext=_set_slot(rs.reward_ext, t, jnp.asarray(reward_ext, jnp.float32), mask),
        discount=_set_slot(rs.discount, t, jnp.asarray(discount, jnp.float32), mask),
        valid=_set_slot(rs.valid, t, True, mask),
    )
    return _write_frame(rs, next_obs, mask)


def num_transitions(rs: ReplayState) -> jax.Array:
    """Number of valid transitions (what `sample` draws from)."""
    return jnp.sum(rs.valid, dtype=jnp.int32)


def _nth_valid(valid: jax.Array, u: jax.Array) -> jax.Array:
    """For each u: the index of the (u+1)-th valid slot, a binary search in the running count
    of valid slots (capacity - 1 for a u past the last one)."""
    cum = jnp.cumsum(valid, dtype=jnp.int32)
    return jnp.minimum(jnp.searchsorted(cum, u, side="right"), valid.shape[-1] - 1)


def draw(rs: ReplayState, key: jax.Array, batch_size: int) -> jax.Array:
    """The slots of a minibatch of batch_size transitions drawn uniformly (with replacement) over
    the valid slots: a uniform integer u in [0, n) picks the (u+1)-th valid slot. Exact for any
    n, and the ring is only read. An empty ring gives the last slot; callers wait for warm-up.
    Under vmap over keys, many minibatches share one search (train draws a learning phase's
    minibatches so)."""
    n = num_transitions(rs)
    u = jax.random.randint(key, (batch_size,), 0, jnp.maximum(n, 1))
    return _nth_valid(rs.valid, u)


def gather(rs: ReplayState, idx: jax.Array) -> Transition:
    """The transitions at slots `idx` (any shape): each slot's frame and the next slot's."""
    nxt = (idx + 1) % rs.capacity
    return Transition(
        obs=rs.frames[idx],
        action=rs.action[idx],
        reward=rs.reward[idx],
        reward_ext=rs.reward_ext[idx],
        discount=rs.discount[idx],
        next_obs=rs.frames[nxt],
    )


def sample(rs: ReplayState, key: jax.Array, batch_size: int) -> Transition:
    """Draw a minibatch of batch_size transitions: `gather` of `draw`'s slots."""
    return gather(rs, draw(rs, key, batch_size))
