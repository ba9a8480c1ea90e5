"""Replay memory: episode boundaries, wrap-around, storage, masking, sampling."""

import jax
import jax.numpy as jnp
import numpy as np

from cmc_jax import replay

OBS_SHAPE = (2, 2, 3)
A = 2
start_episode = jax.jit(replay.start_episode)
add = jax.jit(replay.add)
sample = jax.jit(replay.sample, static_argnums=2)


def frame(ep, step):
    """A frame whose pixels encode (episode, step)."""
    f = np.zeros(OBS_SHAPE, np.uint8)
    f[..., 0] = ep % 256
    f[..., 1] = step
    return f


def run_episodes(rs, lengths, terminated):
    """Write episodes into rs; return rs and the reference list of frames in write order."""
    written = []  # (ep, step, transition to next frame or None)
    for ep, (n, term) in enumerate(zip(lengths, terminated, strict=True)):
        rs = start_episode(rs, frame(ep, 0))
        written.append([ep, 0, None])
        for t in range(n):
            last = t == n - 1
            discount = 0.0 if (last and term) else 1.0
            rs = add(
                rs, frame(ep, t + 1), np.array([ep, t], np.float32), ep * 100.0 + t, -t, discount
            )
            written[-1][2] = discount
            written.append([ep, t + 1, None])
    return rs, written


def random_episodes(seed, n):
    rng = np.random.default_rng(seed)
    return rng.integers(1, 8, size=n).tolist(), (rng.random(n) < 0.5).tolist()


def test_samples_never_pair_frames_across_episodes():
    rs = replay.init(64, OBS_SHAPE, jnp.uint8, A)
    lengths, term = random_episodes(0, 60)  # ~240 frames: the ring wraps three times
    rs, _ = run_episodes(rs, lengths, term)
    b = jax.device_get(sample(rs, jax.random.PRNGKey(1), 4096))
    ep, step = b.obs[:, 0, 0, 0].astype(int), b.obs[:, 0, 0, 1].astype(int)
    np.testing.assert_array_equal(b.next_obs[:, 0, 0, 0], ep)
    np.testing.assert_array_equal(b.next_obs[:, 0, 0, 1], step + 1)
    np.testing.assert_array_equal(b.action, np.stack([ep, step], -1))
    np.testing.assert_array_equal(b.reward, ep * 100.0 + step)
    np.testing.assert_array_equal(b.reward_ext, -step)
    is_last = step + 1 == np.array(lengths)[ep]
    expected_discount = np.where(is_last & np.array(term)[ep], 0.0, 1.0)
    np.testing.assert_array_equal(b.discount, expected_discount)
    assert set(ep) <= set(range(len(lengths)))


def test_wrap_around_matches_a_reference_ring():
    cap = 13
    rs = replay.init(cap, OBS_SHAPE, jnp.uint8, A)
    lengths, term = random_episodes(1, 12)
    rs, written = run_episodes(rs, lengths, term)
    assert len(written) >= 3 * cap
    kept = written[-cap:]
    first_slot = (len(written) - cap) % cap
    valid = np.zeros(cap, bool)
    frames = np.zeros((cap, *OBS_SHAPE), np.uint8)
    for k, (ep, step, disc) in enumerate(kept):
        slot = (first_slot + k) % cap
        frames[slot] = frame(ep, step)
        # A transition counts only if its next frame is still in the ring.
        valid[slot] = disc is not None and k + 1 < cap
    np.testing.assert_array_equal(rs.frames, frames)
    np.testing.assert_array_equal(rs.valid, valid)
    assert int(rs.ptr) == len(written) % cap
    assert int(rs.count) == cap
    assert int(replay.num_transitions(rs)) == valid.sum()


def test_each_frame_is_stored_once_as_uint8():
    cap = 100
    rs = replay.init(cap, (84, 84, 3), jnp.uint8, 3)
    frame_bytes = 84 * 84 * 3
    assert rs.frames.dtype == jnp.uint8
    assert rs.frames.nbytes == cap * frame_bytes
    per_slot_extra = 3 * 4 + 3 * 4 + 1  # action, reward, reward_ext, discount, valid
    total = sum(x.nbytes for x in jax.tree.leaves(rs))
    assert total == cap * (frame_bytes + per_slot_extra) + 8


def test_masked_writes_leave_the_ring_unchanged():
    rs = replay.init(8, OBS_SHAPE, jnp.uint8, A)
    rs, _ = run_episodes(rs, [3, 2], [True, False])
    same = add(rs, frame(9, 9), np.ones(A, np.float32), 5.0, 5.0, 0.0, False)
    same = start_episode(same, frame(9, 0), False)
    for a, b in zip(jax.tree.leaves(rs), jax.tree.leaves(same), strict=True):
        np.testing.assert_array_equal(a, b)


def test_add_before_any_frame_records_nothing():
    rs = replay.init(8, OBS_SHAPE, jnp.uint8, A)
    rs = add(rs, frame(0, 1), np.zeros(A, np.float32), 0.0, 0.0, 1.0)
    assert int(replay.num_transitions(rs)) == 0


def test_fixed_length_scan_with_early_end_under_vmap():
    """The trainer's shape: T-step scans where steps after the episode's end are masked out."""
    seeds, cap, horizon = 2, 32, 5
    ends = jnp.array([[2, 5, 1, 5], [5, 3, 4, 2]])  # episode length of each (seed, episode)

    def episode(rs, ep, length):
        rs = replay.start_episode(rs, jnp.zeros(OBS_SHAPE, jnp.uint8).at[..., 0].set(ep))

        def step(rs, t):
            nxt = jnp.zeros(OBS_SHAPE, jnp.uint8).at[..., 0].set(ep)
            nxt = nxt.at[..., 1].set((t + 1).astype(jnp.uint8))
            live = t < length
            discount = jnp.where(t == length - 1, 0.0, 1.0)
            return replay.add(rs, nxt, jnp.zeros(A), 1.0, 1.0, discount, live), None

        return jax.lax.scan(step, rs, jnp.arange(horizon))[0]

    def fill(rs, lengths):
        for ep in range(lengths.shape[0]):
            rs = episode(rs, ep, lengths[ep])
        return rs

    rs0 = jax.vmap(lambda _: replay.init(cap, OBS_SHAPE, jnp.uint8, A))(jnp.arange(seeds))
    rs = jax.jit(jax.vmap(fill))(rs0, ends)
    np.testing.assert_array_equal(jax.vmap(replay.num_transitions)(rs), ends.sum(1))
    np.testing.assert_array_equal(rs.count, ends.sum(1) + ends.shape[1])
    keys = jax.random.split(jax.random.PRNGKey(0), seeds)
    b = jax.vmap(lambda r, k: replay.sample(r, k, 512))(rs, keys)
    np.testing.assert_array_equal(b.next_obs[..., 0, 0, 0], b.obs[..., 0, 0, 0])
    np.testing.assert_array_equal(b.next_obs[..., 0, 0, 1], b.obs[..., 0, 0, 1] + 1)
    last = b.next_obs[..., 0, 0, 1] == ends[jnp.arange(seeds)[:, None], b.obs[..., 0, 0, 0]]
    np.testing.assert_array_equal(b.discount, np.where(last, 0.0, 1.0))


def test_sampling_is_uniform_over_valid_transitions():
    rs = replay.init(16, OBS_SHAPE, jnp.uint8, A)
    rs, _ = run_episodes(rs, [4, 1, 3], [False, True, False])  # 8 transitions in 11 slots
    b = sample(rs, jax.random.PRNGKey(3), 16_000)
    keys = np.asarray(b.obs[:, 0, 0, 0]) * 10 + np.asarray(b.obs[:, 0, 0, 1])
    values, counts = np.unique(keys, return_counts=True)
    np.testing.assert_array_equal(values, [0, 1, 2, 3, 10, 20, 21, 22])
    assert np.all(np.abs(counts - 2000) < 200)  # ~4.5 std of a binomial(16000, 1/8)


def test_the_nth_valid_slot_is_numpys_searchsorted_in_the_running_count():
    """For rings sparse and dense, every u in [0, n) lands on its valid slot, in order, and a u
    past the end on the last slot."""
    nth = jax.jit(replay._nth_valid)
    rng = np.random.default_rng(0)
    for cap in (2, 7, 64, 1000):
        for density in (0.0, 0.05, 0.5, 0.98, 1.0):
            valid = rng.random(cap) < density
            n = int(valid.sum())
            # Every u < n, then u past the end (one shape a capacity: one compile each)
            u = np.concatenate([np.arange(n), n + np.arange(cap + 2 - n)]).astype(np.int32)
            got = np.asarray(nth(jnp.asarray(valid), jnp.asarray(u)))
            np.testing.assert_array_equal(
                got[:n], np.flatnonzero(valid), err_msg=f"{cap}, {density}"
            )
            assert np.all(got[n:] == cap - 1)


def test_many_minibatches_drawn_at_once_are_each_keys_own():
    """train draws a learning phase's minibatches in one vmap over their keys, before its
    steps: each must be the minibatch its key alone draws (so rows do not depend on it)."""
    rs = replay.init(64, OBS_SHAPE, jnp.uint8, A)
    rs, _ = run_episodes(rs, *random_episodes(1, 30))
    keys = jax.random.split(jax.random.PRNGKey(5), 7)
    at_once = jax.jit(jax.vmap(lambda k: replay.draw(rs, k, 32)))(keys)
    draw = jax.jit(replay.draw, static_argnums=2)
    for k, slots in zip(keys, at_once, strict=True):
        np.testing.assert_array_equal(slots, draw(rs, k, 32))
    one = replay.gather(rs, at_once[3])
    jax.tree.map(np.testing.assert_array_equal, one, sample(rs, keys[3], 32))
