"""bench.py's FLOP count against closed-form counts (BENCHMARKS.md's MFU rests on it)."""

import importlib.util
import inspect
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cmc_jax import config as C
from experiments import bench
from experiments.bench import flops_of

FAKE_LIMITS = {  # a made-up device's rates: the rows' floors, without measuring this machine's
    "matmul_flops_per_s": {"float32": 1e11},
    "bandwidth_bytes_per_s": 1e10,
    "launch_latency_s": 1e-6,
}


def test_flops_of_counts_matmuls_and_convolutions_exactly():
    a, b = jnp.ones((64, 128)), jnp.ones((128, 32))
    assert flops_of(lambda a, b: a @ b, a, b) == 2 * 64 * 128 * 32

    # A VALID 3x3 convolution, stride 2, 84x84x3 -> 41x41x16, batch 8: 2 * outputs * taps.
    x, w = jnp.ones((8, 84, 84, 3)), jnp.ones((3, 3, 3, 16))

    def conv(x, w):
        dims = ("NHWC", "HWIO", "NHWC")
        return jax.lax.conv_general_dilated(x, w, (2, 2), "VALID", dimension_numbers=dims)

    assert flops_of(conv, x, w) == 2 * (8 * 41 * 41 * 16) * (3 * 3 * 3)
    # Arguments in a pytree (a train state, a batch) count the same.
    assert flops_of(lambda p: conv(p["x"], p["w"]), {"x": x, "w": w}) == flops_of(conv, x, w)


def test_bench_train_sweep_ratio_whichever_row_comes_first(monkeypatch):
    # The quick GPU suite measures the 5-seed rows before the 1-seed ones, in separate calls.
    monkeypatch.setattr(bench, "TRAIN_ROWS", {})
    monkeypatch.setattr(bench, "RESULT", {})
    monkeypatch.setattr(bench, "LIMITS", FAKE_LIMITS)
    # State (the ratio's bookkeeping needs no convs), and ci's own warm-up: the program of the
    # other tests' ci state runs, whose compiled episode (in memory or on disk) serves here.
    row = ("ci", "reach", {"warmup_steps": C.ci().agent.warmup_steps}, 10, "state")
    (two,) = bench.bench_train([row], (2,), 1)
    assert "cost_vs_1_seed" not in two
    (one,) = bench.bench_train([row], (1,), 1)
    assert two["cost_vs_1_seed"] == two["s_per_episode"] / one["s_per_episode"]
    assert bench.RESULT["train"] == [two, one]
    # Each row carries its floor: the episode program's loops counted (the 10 steps' scan and
    # the learning phase's), the bound that decides it, and the row's time against it.
    assert "floor_error" not in one and one["trip_counts_known"]
    assert one["floor_s"] == max(one[f"floor_{b}_s"] for b in ("compute", "bandwidth", "latency"))
    assert one["floor_latency_s"] == one["kernels"] * 1e-6 and one["kernels"] > 10 * 5
    assert one["x_floor"] == one["s_per_episode"] / one["floor_s"]
    assert two["floor_gflop"] > one["floor_gflop"] > 0  # two runs: more arithmetic


def test_a_train_row_overrides_each_section_and_refuses_an_unknown_one():
    act = {"updates_per_step": 0, "actor_updates": 0, "cmc.model_updates_per_step": 0}
    cfg = bench.train_row_config(
        "authors", "grasp", {**act, "env.impl": "warp"}, 10, "state", seeds=3
    )
    assert (cfg.agent.updates_per_step, cfg.agent.actor_updates) == (0, 0)
    assert cfg.cmc.model_updates_per_step == 0 and cfg.cmc.plan_lr == C.authors().cmc.plan_lr
    assert (cfg.env.task, cfg.env.impl, cfg.env.episode_length, cfg.env.obs) == (
        "grasp",
        "warp",
        10,
        "state",
    )
    assert cfg.train.seeds == 3 and cfg.agent.lr_critic == C.authors().agent.lr_critic
    with pytest.raises(ValueError, match="train.seeds"):
        bench.train_row_config("ci", "reach", {"train.seeds": 2})


def test_table_cells_pick_by_pattern_and_add_warp_grasp_cells_only():
    keys = lambda cells: [(p, t, o, over.get("env.impl", "jax")) for p, t, o, *_, over in cells]  # noqa: E731
    assert keys(bench.table_cells("*:*:state")) == [
        ("authors", "reach", "state", "jax"),
        ("paper", "reach", "state", "jax"),
        ("authors", "grasp", "state", "jax"),
        ("paper", "grasp", "state", "jax"),
        ("fast", "reach", "state", "jax"),
        ("fast", "grasp", "state", "jax"),
    ]
    # With Warp each grasp cell comes twice; an IMPL field picks one backend.
    both = keys(bench.table_cells("authors:grasp:*", warp=True))
    assert both == [
        ("authors", "grasp", o, i) for o in ("state", "pixels") for i in ("jax", "warp")
    ]
    assert keys(bench.table_cells("*:*:*:warp", warp=True)) == [
        (p, "grasp", o, "warp")
        for p, o in (
            ("authors", "state"),
            ("paper", "state"),
            ("fast", "state"),
            ("authors", "pixels"),
            ("fast", "pixels"),
            ("paper", "pixels"),
        )
    ]
    assert bench.table_cells("*:*:*:warp") == []  # no warp-lang: no Warp cells
    # grasp's physics on the host only where a pattern names it: "*" stays the table's 12
    host = bench.table_cells("*:grasp:pixels:mujoco,authors:reach:state")
    assert keys(host) == [("authors", "reach", "state", "jax")] + [
        (p, "grasp", "pixels", "mujoco") for p in ("authors", "fast", "paper")
    ]
    assert all(c[-1]["env.physics_threads"] == bench.HOST_THREADS for c in host[1:])
    # a pattern that names the host's cells picks only its own: another, of three fields,
    # still matches the table's own impls alone
    both = keys(bench.table_cells("fast:grasp:state,authors:reach:state:mujoco"))
    assert both == [("fast", "grasp", "state", "jax")]
    assert keys(bench.table_cells("fast:grasp:*:*")) == [
        ("fast", "grasp", o, "jax") for o in ("state", "pixels")
    ]
    # Every preset x task x obs of the README's table is a cell, the replays of 20 pixel
    # runs capped where the preset's would not fit a card.
    assert len(bench.TABLE_CELLS) == 12 and len(bench.table_cells("*")) == 12
    for p, _task, o, T, n, over in bench.TABLE_CELLS:
        assert T in (10, 50) and n >= 1
        if o == "pixels":
            assert (
                min(over.get("replay_capacity", 10**9), C.preset(p).agent.replay_capacity) <= 25_000
            )


def test_table_refuses_cells_that_match_nothing_before_measuring(monkeypatch, tmp_path):
    monkeypatch.setattr(bench, "OUT_PATH", None)
    monkeypatch.setattr(bench, "RESULT", {})
    out = tmp_path / "t.json"
    argv = ["--suite", "cpu", "--sections", "table", "--cells", "paper:reech:*", "--out", str(out)]
    with pytest.raises(SystemExit, match="matches no cell; the cells: authors:reach:state"):
        bench.main(argv)
    assert not out.exists() and bench.RESULT == {}  # nothing measured, nothing written


def test_a_table_cell_times_a_mixed_program_of_20_runs_with_the_convs_asked(monkeypatch):
    calls = []

    def fake_train(programs, seeds_list, episodes, axes, one_axis, mixed=False):
        calls.append((programs, seeds_list, axes, mixed))
        return [{"s_per_episode": 2.0, "seed_axis": "split"}]

    monkeypatch.setattr(bench, "bench_train", fake_train)
    monkeypatch.setattr(bench, "OUT_PATH", None)
    (row,) = bench.bench_table(bench.table_cells("authors:reach:pixels"), convs="plain")
    ((programs, seeds_list, axes, mixed),) = calls
    assert seeds_list == (20,) and axes == ("auto",) and mixed
    assert programs[0][2] == {**bench.PLAIN_CONVS, "replay_capacity": 25_000}
    # 2 s an episode of 50 steps, 10K episodes: 20000 s
    assert row["protocol_hours"] == 2.0 * 10_000 / 3600 and row["protocol_episodes"] == 10_000
    bench.bench_table(bench.table_cells("fast:reach:pixels"))
    assert calls[-1][0][0][2] == bench.AUTO_CONVS and calls[-1][0][0][3] == 10  # T = 10
    # conv_form's A/B: the same cell with the learning convs' form named, the rest the defaults
    bench.bench_table(bench.table_cells("fast:reach:pixels"), conv_form="xla")
    assert calls[-1][0][0][2] == {**bench.AUTO_CONVS, "conv_form": "xla"}
    assert calls[-1][2] == ("auto",)  # the axis follows the form, as the runner's would
    bench.bench_table(bench.table_cells("fast:reach:pixels"), phase_inputs="in_steps")
    assert calls[-1][0][0][2] == {**bench.AUTO_CONVS, **bench.IN_STEPS}


def test_stepparts_times_each_part_of_the_acting_step_and_each_lever(monkeypatch):
    monkeypatch.setattr(bench, "OUT_PATH", None)
    monkeypatch.setattr(bench, "RESULT", {})
    monkeypatch.setattr(bench, "LIMITS", FAKE_LIMITS)
    whole = []

    def fake_train(programs, seeds_list, episodes):
        whole.append((programs, seeds_list))
        return [{"s_per_episode": 0.5}]

    monkeypatch.setattr(bench, "bench_train", fake_train)
    # Each part is traced (a shape or type error in it fails here) but neither compiled nor
    # timed, and the envs are built but not rolled out: compiling it all was 38 s of the
    # suite. The k-th part's time is k ms; its floor counts its fully unrolled scans.
    calls = []

    def fake_timed(fn, *args, repeats=5):
        calls.append(jax.make_jaxpr(fn)(*args))
        return 0.0, 1e-3 * len(calls), calls[-1]

    def fake_floor(jaxpr, fn, args, t, limits, *dtype):
        unrolled = [u for u in re.findall(r"unroll=(\d+)", str(jaxpr)) if int(u) > 1]
        return {"floor_s": 1e-4, "unrolled_scans": len(unrolled), "floor_gflop": 1.0}

    rollouts = []  # the envs the physics and render rows roll out (tracing one costs seconds)

    def fake_rollout(env, steps):
        rollouts.append((env.renderer, steps))
        return lambda keys: keys

    monkeypatch.setattr(bench, "random_rollout", fake_rollout)
    monkeypatch.setattr(bench, "timed", fake_timed)
    monkeypatch.setattr(bench.floors, "row_floor", fake_floor)
    with pytest.raises(ValueError, match="grasp's only"):
        bench.bench_stepparts("ci", "reach", 2, 2, (1,), impl="warp")
    warp = importlib.util.find_spec("warp") is not None  # the ecosystem extra: CI has it
    rows = bench.bench_stepparts("ci", "reach", runs_n=2, steps=2, threads=(2,))
    parts = [
        (r["part"], r.get("render_threads") or r.get("renderer"), r.get("unroll")) for r in rows
    ]
    choose = "choose action (actor, planner, noise)"
    renders = [("physics + render", 2, None)] + warp * [("physics + render", "warp", None)]
    assert parts[: 5 + warp] == [
        ("physics", None, None),
        *renders,
        ("encode", None, None),
        (choose, None, False),
        (choose, None, True),
    ]
    parts_ms = [r["ms_per_step"] for r in rows[: 6 + warp]]
    assert parts_ms == pytest.approx([k / 2 for k in range(1, 7 + warp)])
    for r in rows[1 : 2 + warp]:
        assert r["render_ms_per_frame"] == (r["ms_per_step"] - rows[0]["ms_per_step"]) / 2
    rows = rows[:2] + rows[2 + warp :]  # the OpenGL rows' places below
    assert rows[5]["part"] == "replay add" and rows[5]["ring_slots"] == 3
    for r in rows[:6]:
        assert r["ms_per_step"] > 0 and r["floor_s"] > 0 and r["runs"] == 2
    # the second action-choice row is the unrolled planner's: its scans fully unrolled
    loops, unrolled = rows[3], rows[4]
    assert loops["unrolled_scans"] == 0 < unrolled["unrolled_scans"]
    # physics without a renderer, then OpenGL on 2 threads, then (with warp-lang) Warp's
    drawers = [None if r is None else getattr(r, "threads", "warp") for r, _ in rollouts]
    assert drawers == [None, 2] + warp * ["warp"] and {s for _, s in rollouts} == {2}
    # the whole step, acting only (no update of any kind), once per lever, 20K-frame replays
    # (the planner's loops pinned where no lever unrolls them: 'auto' would on a GPU)
    assert all(type(p[0][2]["cmc.plan_unroll"]) is bool for p, _ in whole)
    levers = [
        {
            k: v
            for k, v in p[0][2].items()
            if k not in (*bench.ACTING, "replay_capacity") and (k, v) != ("cmc.plan_unroll", False)
        }
        for p, _ in whole
    ]
    assert levers == [
        {},
        *warp * [{"env.renderer": "warp"}, {"env.renderer": "warp", "cmc.plan_unroll": True}],
        {"cmc.plan_unroll": True},
        {"env.render_threads": 2},
        {"cmc.plan_unroll": True, "env.render_threads": 2},
    ]
    for programs, seeds_list in whole:
        ((preset, task, over, steps, obs),) = programs
        assert (preset, task, steps, obs, seeds_list) == ("ci", "reach", 2, "pixels", (2,))
        assert over["replay_capacity"] == 20_000 and all(over[k] == 0 for k in bench.ACTING)
    assert [r["ms_per_step"] for r in rows[6:]] == [250.0] * (4 + 2 * warp)  # 0.5 s / 2 steps


def test_the_goal_rows_time_what_issue_21_names_and_say_how_far_each_is(monkeypatch):
    monkeypatch.setattr(bench, "OUT_PATH", None)
    monkeypatch.setattr(bench, "RESULT", {})
    monkeypatch.setattr(bench, "LIMITS", FAKE_LIMITS)
    calls = []

    def fake_train(programs, seeds_list, episodes, axes=("vmap",), one_axis="vmap"):
        calls.append((programs, seeds_list, axes, one_axis))
        return [{"s_per_episode": 0.1 * len(calls), "episode_length": programs[0][3]}]

    def fake_updates(presets, peak, dtype_name, with_peer, dtypes, batch_size, s2d, model_rows):
        calls.append(("updates", presets, dtypes, batch_size, s2d, with_peer, model_rows))
        row = {"what": "actor-critic update", "conv_s2d": False, "ms_per_update": 9.0}
        return [row, {**row, "conv_s2d": True, "ms_per_update": 2.44}]

    monkeypatch.setattr(bench, "bench_train", fake_train)
    monkeypatch.setattr(bench, "bench_updates", fake_updates)
    monkeypatch.setattr(bench.jax, "devices", lambda: [type("D", (), {"platform": "gpu"})()])
    rows = bench.bench_goals(runs=20, seeds=5, episodes=3)
    keys = ("reach", "grasp", "grasp", "grasp", "update", "fast5", "fast5", "fast5")
    assert [(r["goal_row"], r["goal"]) for r in rows] == [
        (bench.GOALS[k][0], bench.GOALS[k][2]) for k in keys
    ]
    reach, grasp, unrolled, host, upd, fast, in_steps, before = calls
    for (programs, seeds, axes, _), task in ((reach, "reach"), (grasp, "grasp")):
        ((preset, t, over, length, obs),) = programs
        assert (preset, t, length, obs, seeds, axes) == (
            "authors",
            task,
            50,
            "pixels",
            (20,),
            ("vmap",),
        )
        assert over["updates_per_step"] == 0 and over["env.renderer"] == "warp"
        assert over["compute_dtype"] == "auto" and over["replay_capacity"] == 20_000
        assert over.get("env.impl") == ("warp" if task == "grasp" else None)
        assert "env.warp_phases" not in over
    # grasp again with its phases unrolled (the A/B), otherwise the same program
    assert {**grasp[0][0][2], "env.warp_phases": "unrolled"} == unrolled[0][0][2]
    # and on MuJoCo's C physics on the host (Warp's frames still), otherwise the same program
    threads = host[0][0][2]["env.physics_threads"]
    assert 1 <= threads <= 8 and host[1:] == grasp[1:]
    assert {**grasp[0][0][2], "env.impl": "mujoco", "env.physics_threads": threads} == host[0][0][2]
    # On a GPU the update is bf16 with conv_s2d (the defaults), and that row is the goal's; the
    # model rows (timed in float32 only: a bf16-only call failed on the card) are not asked for.
    assert upd == ("updates", ("fast",), ("bfloat16",), 256, True, False, False)
    assert rows[4]["value"] == 2.44 and rows[4]["x_goal"] == 2.44 / 1.22
    # The acting rows are ms a step; the fast rows a 10-step episode times 5: the defaults on
    # auto's axis, then with the phase's inputs computed in its steps (the defaults before
    # phase_inputs), then XLA's convs under map (the defaults before conv_form), else the same.
    assert rows[0]["value"] == 1e3 * 0.1 / 50 and rows[0]["x_goal"] == rows[0]["value"] / 1.5
    assert fast[0][0][:2] == before[0][0][:2] == ("fast", "reach") and fast[0][0][3] == 10
    assert (fast[2], fast[3], before[2], before[3]) == (("auto",), "auto", ("map",), "map")
    assert fast[0][0][2]["conv_form"] == "auto" and fast[0][0][2]["env.renderer"] == "warp"
    assert {**fast[0][0][2], "conv_form": "xla"} == before[0][0][2]
    assert "phase_inputs" not in fast[0][0][2] and in_steps[1:] == fast[1:]
    assert {**fast[0][0][2], "phase_inputs": "in_steps"} == in_steps[0][0][2]
    assert rows[5]["value"] == 5 * (0.1 * 6) and rows[7]["value"] == 5 * (0.1 * 8)
    assert bench.RESULT == {}  # the fakes record nothing; bench_goals adds no section of its own
    # `rows` picks the goal rows to time; a name outside GOALS is refused before any is timed.
    calls.clear()
    assert [r["goal_row"] for r in bench.bench_goals(rows=("update",))] == [
        bench.GOALS["update"][0]
    ]
    assert [c[0] for c in calls] == ["updates"]
    with pytest.raises(ValueError, match="no goal rows"):
        bench.bench_goals(rows=("reach", "grsap"))
    assert len(calls) == 1
    # grasp on the host's physics alone, a row for each thread count, else the same program
    calls.clear()
    bench.bench_goals(rows=("grasp",), grasp_on=("host",), host_threads=(4, 16))
    assert [c[0][0][2]["env.physics_threads"] for c in calls] == [4, 16]
    assert {**calls[1][0][0][2], "env.physics_threads": threads} == host[0][0][2]
    with pytest.raises(ValueError, match="grasp_on"):
        bench.bench_goals(rows=("grasp",), grasp_on=("card",))


def test_bench_updates_refuses_model_rows_without_float32_before_it_builds_anything():
    """The model update and the peer are timed in float32: asked for with bf16 alone, bench_goals'
    first update call on the card failed after 5 minutes of rows; now it fails at once."""
    with pytest.raises(ValueError, match="timed in float32"):
        bench.bench_updates(("fast",), None, "bfloat16", False, ("bfloat16",))
    with pytest.raises(ValueError, match="timed in float32"):
        bench.bench_updates(("fast",), None, "bfloat16", True, ("bfloat16",), model_rows=False)


def test_convlayers_traces_every_form_of_each_kind_of_conv(monkeypatch):
    """Every row of bench's convlayers (a fast conv in each form) traces: a shape or padding
    error fails here, not on the card (the H200 lost the section to one on 2026-12-23). Traced,
    neither compiled nor timed."""
    monkeypatch.setattr(bench, "OUT_PATH", None)
    monkeypatch.setattr(bench, "RESULT", {})
    monkeypatch.setattr(bench, "LIMITS", None)
    monkeypatch.setattr(
        bench, "timed", lambda fn, *a, repeats=5: (0.0, 1e-3, jax.make_jaxpr(fn)(*a))
    )
    layers = ("encoder_2", "decoder_0", "output")  # odd-sized pads, subpixel, packed output
    rows = bench.bench_convlayers(batch=1, dtype="float32", size=16, layers=layers)
    got = {(r["layer"], r["impl"], r["part"]) for r in rows}
    assert len(got) == len(rows) == 2 * (5 + 4 + 7)
    assert ("encoder_2", "s2d", "fwd_bwd") in got and ("output", "packed", "forward") in got
    assert ("encoder_2", "pallas", "fwd_bwd") in got
    assert ("output", "packed pallas", "fwd_bwd") in got


def test_an_unknown_section_is_refused_before_measuring_and_every_section_has_its_branch(
    monkeypatch, tmp_path
):
    monkeypatch.setattr(bench, "OUT_PATH", None)
    monkeypatch.setattr(bench, "RESULT", {})
    out = tmp_path / "s.json"
    argv = ["--suite", "cpu", "--sections", "train,actfroms", "--out", str(out)]
    with pytest.raises(SystemExit, match=r"unknown section\(s\) \['actfroms'\]; the sections: "):
        bench.main(argv)
    assert not out.exists() and bench.RESULT == {}  # the train section did not run first
    branches = re.findall(r'section == "(\w+)"', inspect.getsource(bench._run_sections))
    assert sorted(branches) == sorted(bench.SECTIONS)


def test_readings_split_in_two_sections_that_between_them_time_every_row_once():
    """`readings` (state) and `readingspixels` (the authors' pixel runs, a GPU's): the rows the
    one section timed before its split (it overran a 480 s command), none twice, none lost."""

    def timed(calls):  # (preset, task, obs, runs, axis) of every row the calls time
        return [
            (r[0], r[1], r[4] if len(r) > 4 else "pixels", n, axis)
            for rows, sizes, axes in calls
            for r in rows
            for n in sizes
            for axis in axes
        ]

    state, pixels = timed(bench.readings_rows(True, False)), timed(bench.readings_rows(True, True))
    assert {r[2] for r in state} == {"state"} and {r[2] for r in pixels} == {"pixels"}
    assert len(state) == len(set(state)) == 3 * 3 + 1  # 3 rows x 1/20/80 runs, map at 20
    assert sorted(pixels) == sorted(
        ("authors", task, "pixels", n, axis)
        for task in ("reach", "grasp")
        for n in (1, 5, 20)
        for axis in ("map", "vmap")
    )
    ((small, sizes, _),) = bench.readings_rows(True, True)[1:]
    assert sizes == (20,) and all(r[2] == {"replay_capacity": 25_000} for r in small)
    assert bench.readings_rows(False, False)[0][1] == (1, 20)  # no 80-run rows on the CPU
    with pytest.raises(SystemExit, match="need a GPU"):
        bench.readings_rows(False, True)
    assert {"readings", "readingspixels"} <= set(bench.SECTIONS)


def test_host_parts_time_the_round_trip_in_each_form_and_the_hosts_physics(monkeypatch):
    """impl 'mujoco''s step taken apart: per batch, the round trip packed, as six arrays and
    with no callback (each program has one host call a step, or none: a callback whose result
    went unused would be removed by XLA and time nothing), then the host's physics alone on
    each thread count, every row recorded under host_parts."""
    monkeypatch.setattr(bench, "RESULT", {})
    monkeypatch.setattr(bench, "OUT_PATH", None)
    compiled = []
    timed = bench.timed

    def spy(fn, *args, **kw):
        compiled.append(jax.jit(fn).lower(*args).compile().as_text())
        return timed(fn, *args, **kw)

    monkeypatch.setattr(bench, "timed", spy)
    rows = bench.bench_host_parts((2,), (1, 2), steps=3)
    assert [(r["part"], r.get("form"), r.get("physics_threads")) for r in rows] == [
        ("round trip", "packed", None),
        ("round trip", "arrays", None),
        ("round trip", "none", None),
        ("host physics", None, 1),
        ("host physics", None, 2),
    ]
    assert [text.count("xla_ffi_python_cpu_callback") for text in compiled] == [1, 1, 0]
    assert all(r["batch"] == 2 and r["ms_per_step"] > 0 for r in rows)
    assert bench.RESULT["host_parts"] == rows


def test_host_context_times_the_callback_in_its_program_and_called_directly(monkeypatch):
    """Each step of the jitted rollout calls the host once (a warm-up run and 3 timed), and the
    last run's inputs are handed to it again directly, back to back and after a gap."""
    from cmc_jax.envs import grasp

    monkeypatch.setattr(bench, "RESULT", {})
    monkeypatch.setattr(bench, "OUT_PATH", None)
    seen = []
    call = grasp._HostPhases._call
    monkeypatch.setattr(
        grasp._HostPhases, "_call", lambda self, x: seen.append(np.array(x)) or call(self, x)
    )
    made = []
    pool = grasp._HostPhases.pool
    monkeypatch.setattr(
        grasp._HostPhases, "pool", lambda self: made.append(len(seen)) or pool(self)
    )
    rows = bench.bench_host_context((2,), (2,), steps=3, gap_ms=0.5, pools=("first",), profile=1)
    # the pool made before any call; then a warm-up and one traced rollout for the profile
    assert made[0] == 0 and len(seen) == 4 * 3 + 2 * 3 + 2 * 3
    for replayed in (seen[12:15], seen[15:18]):  # the last run's inputs, as they were
        for got, want in zip(replayed, seen[9:12], strict=True):
            np.testing.assert_array_equal(got, want)
    (row,) = rows
    assert (row["batch"], row["physics_threads"], row["gap_ms"]) == (2, 2, 0.5)
    assert row["pool_made"] == "first" and row["callback_thread_cpus"] >= 1
    assert all(row[k] > 0 for k in row if k.endswith("_ms"))
    lines = row["profile_per_step"]  # on a CPU, the host's lines of the trace
    assert lines and all(0 < p["busy_ms"] <= p["span_ms"] for p in lines.values())
    assert bench.RESULT["host_context"] == rows


def test_hostspeed_reads_a_cgroup_quota_and_times_mujoco_on_the_host():
    from cmc_jax.envs import grasp
    from experiments import hostspeed

    assert hostspeed.cpu_quota("max 100000") is None
    assert hostspeed.cpu_quota("400000 100000\n") == 4.0
    assert hostspeed.cpu_quota(None, "-1", "100000") is None  # v1: no limit
    assert hostspeed.cpu_quota(None, "150000", "100000") == 1.5
    m, env = hostspeed.grasp_model(), grasp.GraspEnv(pixels=False, impl="mujoco").mj_model
    assert (m.opt.iterations, m.opt.ls_iterations) == (env.opt.iterations, env.opt.ls_iterations)
    got = hostspeed.yardsticks(m, steps=20, threads=(1, 2))
    assert 0 < got["mj_step_us"] < 1e4 and got["python_loop_1e5_us"] > 0
    rates = got["rollout_world_steps_per_ms"]
    assert "1" in rates and set(rates) <= {"1", "2"} and all(r > 0 for r in rates.values())
