"""experiments/floors.py: the kernels, bytes and FLOPs a row's floor divides, against a
hand-written HLO module and closed forms, and the floor's arithmetic."""

import functools

import jax
import jax.numpy as jnp
import pytest

from experiments import floors

T = "(s32[], f32[4,8]{1,0}, f32[1000,8]{1,0})"
TRIP = '{"known_trip_count":{"n":"10"}}'
HLO = f"""HloModule m, entry_computation_layout={{(f32[4,8]{{1,0}})->f32[4,8]{{1,0}}}}

%fused_add (p0: f32[4,8], p1: f32[4,8]) -> f32[4,8] {{
  %p0 = f32[4,8]{{1,0}} parameter(0)
  %p1 = f32[4,8]{{1,0}} parameter(1)
  ROOT %a = f32[4,8]{{1,0}} add(%p0, %p1)
}}

%fused_write (p0.1: f32[1000,8], p1.1: f32[1,8], p2: s32[]) -> f32[1000,8] {{
  %p0.1 = f32[1000,8]{{1,0}} parameter(0)
  %p1.1 = f32[1,8]{{1,0}} parameter(1)
  %p2 = s32[] parameter(2)
  %z = s32[] constant(0)
  %n = f32[1,8]{{1,0}} negate(%p1.1)
  ROOT %d = f32[1000,8]{{1,0}} dynamic-update-slice(%p0.1, %n, %p2, %z)
}}

%fused_take (p0.2: f32[1000,8], p1.2: s32[]) -> f32[4,8] {{
  %p0.2 = f32[1000,8]{{1,0}} parameter(0)
  %p1.2 = s32[] parameter(1)
  %z.1 = s32[] constant(0)
  ROOT %s = f32[4,8]{{1,0}} dynamic-slice(%p0.2, %p1.2, %z.1), dynamic_slice_sizes={{4,8}}
}}

%one (q: f32[4,8]) -> f32[4,8] {{
  %q = f32[4,8]{{1,0}} parameter(0)
  ROOT %e = f32[4,8]{{1,0}} exponential(%q)
}}

%two (q.1: f32[4,8]) -> f32[4,8] {{
  %q.1 = f32[4,8]{{1,0}} parameter(0)
  %e.1 = f32[4,8]{{1,0}} exponential(%q.1)
  ROOT %e.2 = f32[4,8]{{1,0}} exponential(%e.1)
}}

%body (t: {T}) -> {T} {{
  %t = {T} parameter(0)
  %i = s32[] get-tuple-element(%t), index=0
  %x = f32[4,8]{{1,0}} get-tuple-element(%t), index=1
  %buf = f32[1000,8]{{1,0}} get-tuple-element(%t), index=2
  %y = f32[4,8]{{1,0}} fusion(%x, %x), kind=kLoop, calls=%fused_add
  %row = f32[1,8]{{1,0}} slice(%y), slice={{[0:1], [0:8]}}
  %buf2 = f32[1000,8]{{1,0}} fusion(%buf, %row, %i), kind=kLoop, calls=%fused_write
  %pr = pred[] constant(true)
  %c = f32[4,8]{{1,0}} conditional(%pr, %y, %y), true_computation=%one, false_computation=%two
  ROOT %o = {T} tuple(%i, %c, %buf2)
}}

%cond (t.1: {T}) -> pred[] {{
  %t.1 = {T} parameter(0)
  %i.1 = s32[] get-tuple-element(%t.1), index=0
  %k = s32[] constant(10)
  ROOT %lt = pred[] compare(%i.1, %k), direction=LT
}}

ENTRY %main (a: f32[4,8], b: f32[1000,8], c: f32[2,8]) -> f32[4,8] {{
  %a = f32[4,8]{{1,0}} parameter(0)
  %b = f32[1000,8]{{1,0}} parameter(1)
  %c.1 = f32[2,8]{{1,0}} parameter(2)
  %idx = s32[2,1]{{1,0}} constant({{ {{3}}, {{7}} }})
  %sc = f32[1000,8]{{1,0}} scatter(%b, %idx, %c.1), update_window_dims={{1}}, to_apply=%fused_add
  %z.2 = s32[] constant(0)
  %t.2 = {T} tuple(%z.2, %a, %b)
  %w = {T} while(%t.2), condition=%cond, body=%body, backend_config={TRIP}
  %wb = f32[1000,8]{{1,0}} get-tuple-element(%w), index=2
  %got = f32[4,8]{{1,0}} fusion(%wb, %z.2), kind=kLoop, calls=%fused_take
  ROOT %g = f32[4,8]{{1,0}} custom-call(%got), custom_call_target="foo"
}}
"""


def test_kernels_and_bytes_of_a_hand_written_module():
    # Body: the add fusion reads 2 x 128 B and writes 128 (384); the slice moves its 32-B row
    # twice (64); the in-place write reads the row (32) and the index (4) and writes the 32-B
    # update, not the 32-KB buffer (68); the conditional costs its dearer branch, two
    # exponentials of 128 B in and out (2 launches, 512 B): 5 launches, 1028 B. Condition: one
    # compare, 4 + 4 B in and 1 out. Loop: 10 x (5 + 1) + 1 = 61 launches, 10 x 1037 + 9 B.
    # Entry: the slice fusion reads 128 B of the buffer, the index (4) and writes 128 (260); the
    # custom call reads and writes 128 (256); the scatter (a vmapped replay write) updates the
    # 32-KB buffer in place: it moves its 64-B update twice (128).
    k = floors.kernels(HLO)
    want = {"launches": 64, "bytes": 10 * 1037 + 9 + 260 + 256 + 128, "trip_counts_known": True}
    assert k == want
    unknown = floors.kernels(HLO.replace("backend_config=" + TRIP, ""))
    assert unknown["launches"] == 6 + 1 + 3 and not unknown["trip_counts_known"]
    with pytest.raises(ValueError, match="no ENTRY"):
        floors.kernels("HloModule empty\n")
    # The same walk, kernel by kernel: each one's bytes and launches times its loop's trips,
    # summing to the totals; the dearest first (the add fusion: 10 x 384 B).
    rows = floors.dearest_kernels(HLO, top=100)
    assert sum(r["bytes"] for r in rows) == want["bytes"]
    assert sum(r["launches"] for r in rows) == want["launches"]
    by = {r["kernel"]: r for r in rows}
    assert by["y"]["bytes"] == 3840 and by["y"]["launches"] == 10 and rows[0]["kernel"] == "y"
    assert by["lt"]["launches"] == 11 and "e" not in by and by["e.2"]["launches"] == 10
    top2 = floors.dearest_kernels(HLO, top=2)  # the exponentials tie: the first one drawn
    assert [(r["kernel"], r["bytes"]) for r in top2] == [("y", 3840), ("e.1", 2560)]


def test_counts_of_a_compiled_scan_grow_with_its_trip_count_and_flops_are_exact():
    x = jnp.ones((64, 64))

    def scan(n):
        return lambda x: jax.lax.scan(lambda u, _: (jnp.tanh(u @ u), 0.0), x, None, length=n)[0]

    counts = [floors.kernels(jax.jit(scan(n)).lower(x).compile().as_text()) for n in (7, 14, 21)]
    launches = [c["launches"] for c in counts]
    moved = [c["bytes"] for c in counts]
    # XLA's own cost analysis counts the body once; these count it n times.
    assert launches[1] - launches[0] == launches[2] - launches[1] > 7
    assert moved[1] - moved[0] == pytest.approx(moved[2] - moved[1])
    assert moved[1] - moved[0] >= 7 * 2 * 64 * 64 * 4  # at least the matmul's read and write
    assert floors.flops(scan(7), x) == 7 * 2 * 64**3


def test_flops_of_convolutions_grouped_or_not_and_of_a_cond():
    x = jnp.ones((2, 10, 12, 3))
    w = jnp.ones((3, 3, 3, 8))

    def conv(x, w):
        return jax.lax.conv_general_dilated(
            x, w, (1, 1), "SAME", dimension_numbers=("NHWC", "HWIO", "NHWC")
        )

    one = 2 * (2 * 10 * 12 * 8) * (3 * 3 * 3)  # 2 x outputs x (window x input channels)
    assert floors.flops(conv, x, w) == one
    # Five runs' convolutions under vmap: one grouped convolution, five times the FLOPs.
    assert floors.flops(jax.vmap(conv), jnp.stack([x] * 5), jnp.stack([w] * 5)) == 5 * one
    # A cond costs its dearer branch; a jitted call inside counts too.
    pick = lambda p, x, w: jax.lax.cond(p, lambda: jax.jit(conv)(x, w).sum(), lambda: x.sum())  # noqa: E731
    assert floors.flops(pick, True, x, w) == one


def test_flops_of_pallas_convs_count_every_program_of_their_kernels():
    """pallas_conv's kernels: a shifted matmul over n rows of a kh x kw kernel is 2 n C F kh kw
    FLOPs (C, F its padded channels); its backward, the same for the input's gradient and for
    the kernel's (every program's steps: those past the rows are computed, then masked); vmap
    adds a grid axis, so five runs are five times one."""
    from cmc_jax import pallas_conv

    x, w, pads = jnp.ones((2, 7, 6, 3)), jnp.ones((3, 3, 3, 5)), ((1, 1), (1, 1))
    n = pallas_conv.gram_rows(2 * 9 * 8)  # the padded grid's rows, rounded to whole blocks
    fwd = 2 * n * 16 * 16 * 9  # 3 and 5 channels padded to 16
    assert floors.flops(lambda x, w: pallas_conv.conv(x, w, pads), x, w) == fwd
    grad = jax.grad(lambda x, w: pallas_conv.conv(x, w, pads).sum(), argnums=(0, 1))
    assert floors.flops(grad, x, w) == 3 * fwd
    assert floors.flops(jax.vmap(grad), jnp.stack([x] * 5), jnp.stack([w] * 5)) == 15 * fwd


def test_the_floor_is_the_largest_bound_and_names_it():
    limits = {
        "matmul_flops_per_s": {"float32": 1e12, "bfloat16": 4e12},
        "bandwidth_bytes_per_s": 1e11,
        "launch_latency_s": 1e-6,
    }
    f = floors.floor(2e9, 1e8, 100, limits, "float32")  # 2 ms, 1 ms, 0.1 ms
    assert (f["floor_s"], f["bound"]) == (pytest.approx(2e-3), "compute")
    f = floors.floor(2e9, 1e8, 100, limits, "bfloat16")  # 0.5 ms, 1 ms, 0.1 ms
    assert (f["floor_s"], f["bound"]) == (pytest.approx(1e-3), "bandwidth")
    f = floors.floor(float("nan"), 1e8, 5000, limits, "float16")  # float32's rate; 5 ms
    assert (f["floor_s"], f["bound"]) == (pytest.approx(5e-3), "latency")


def test_the_bandwidth_probe_moves_the_bytes_it_divides_by():
    # The probe's passes stay a loop (XLA fusing them would move one pass's bytes and report
    # `passes` times the bandwidth), and the bytes it divides by are each pass's read and write
    # of 1 MiB, plus at most one copy of the argument into the loop's buffer.
    one_pass = 2 * 2**20
    for passes in (1, 6):
        fn, x, nbytes = floors.stream_probe(1, passes)
        assert ("while" in fn.as_text()) == (passes > 1)
        copies = 1 if passes > 1 else 0
        assert passes * one_pass <= nbytes <= (passes + copies) * one_pass + 1024
        assert float(fn(x)[0]) == pytest.approx(
            functools.reduce(lambda u, _: u * 0.5 + 1.0, range(passes), 1.0)
        )


def test_the_profile_sums_each_event_of_the_calls_it_traced(tmp_path):
    """kernel_profile reads jax.profiler's Perfetto trace: 3 calls of a program on a CPU give
    the XLA ops' events once a call each, their time a call, dearest first."""
    f = jax.jit(lambda x: jnp.tanh(x @ x).sum())
    x = jnp.ones((128, 128))
    prof = floors.kernel_profile(f, x, calls=3, top=50, trace_dir=str(tmp_path))
    assert prof and all(r["us"] > 0 and r["top"] for r in prof.values())
    runs = [
        e for r in prof.values() for e in r["top"] if e[0].endswith("ExecuteHelperOnSingleDevice")
    ]
    assert [n for _, _, n in runs] == [1.0]  # one execution a call: the 3 calls were counted
    for r in prof.values():
        times = [us for _, us, _ in r["top"]]
        assert times == sorted(times, reverse=True)
        assert r["us"] >= sum(times) - 1e-6
        # the union of a line's events: at most their sum, within the span they lie in
        assert 0 < r["busy_us"] <= r["us"] + 1e-6 and r["busy_us"] <= r["span_us"] + 1e-6


def test_the_profile_of_a_donating_step_feeds_each_call_the_last_output(tmp_path):
    """carry=True traces a step that donates its state (an episode of runs.episode_fn): each
    call gets the last call's state, so the calls run (a reused donated buffer would raise),
    and the step ran 1 + calls times."""
    step = jax.jit(lambda s, d: (s + d, jnp.sum(s)), donate_argnums=0)
    state = [jnp.zeros((64,))]

    def tracked(s, d):
        out = step(s, d)
        state[0] = out[0]
        return out

    prof = floors.kernel_profile(
        tracked, state[0], jnp.ones((64,)), calls=3, trace_dir=str(tmp_path), carry=True
    )
    assert prof
    assert float(state[0][0]) == 4.0  # the warm-up call and the 3 traced ones
