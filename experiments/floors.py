"""The floor of a benchmark row: the least time its program could take on this device.

A program cannot run faster than its arithmetic at the device's matmul rate, than the bytes it
moves at the device's memory bandwidth, or than its kernel launches one after another at the
device's launch latency. The floor is the largest of the three, and the bound it names says what
a faster program would have to cut (issue 21):

    floor = max(FLOPs / peak rate, bytes / bandwidth, kernels x launch latency)

XLA's cost analysis counts a loop's body once, whatever its trip count (HloCostAnalysis::
HandleWhile), and our programs are loops (an episode's scan, the learning phase's scans), so the
counts here walk the loops themselves:
- FLOPs (`flops`): the jaxpr's matmuls and convolutions, 2 x output size x contraction size each,
  times the trip count of every scan or loop around them and, inside a Pallas kernel, times its
  grid's programs (pallas_conv's kernels); elementwise arithmetic is not counted
  (a few FLOPs per byte it moves: the bandwidth bound covers it).
- bytes (`kernels`): what each kernel of the optimised HLO reads and writes, times its loop's
  trip count; a kernel that updates a buffer in place (dynamic-update-slice, scatter: the
  replay's write) counts the update it writes, and one that takes a slice of a buffer
  (dynamic-slice, gather, slice: the replay's sample) counts the slice it reads, not the whole
  buffer.
- kernels (`kernels`): each instruction of the optimised HLO that launches work, times its trip
  count.
The rate, the bandwidth and the latency are measured in the same process as the rows
(`machine_limits`), so a row and its floor always come from one machine.
"""

from __future__ import annotations

import collections
import dataclasses
import glob
import gzip
import json
import math
import os
import re
import statistics
import tempfile
import time
from collections.abc import Callable
from typing import Any

import jax
import jax.extend
import jax.numpy as jnp

FREE = frozenset(
    {
        "parameter",
        "constant",
        "get-tuple-element",
        "tuple",
        "bitcast",
        "after-all",
        "opt-barrier",
        "partition-id",
        "replica-id",
        "add-dependency",
    }
)
"""Opcodes that launch nothing: they name, bundle or reinterpret buffers."""

_HEADER = re.compile(r"^(?:ENTRY\s+)?%?([\w.\-]+)\s.*\{\s*$")
_NAME = re.compile(r"^\s*(?:ROOT\s+)?%?([\w.\-]+)\s*=\s*(.*)$")
_ARRAY = re.compile(r"\b([a-z]+[0-9]*(?:e[0-9]m[0-9](?:fn|fnuz)?)?)\[([0-9,]*)\]")
_CALLED = {
    "body": re.compile(r"\bbody=%?([\w.\-]+)"),
    "condition": re.compile(r"\bcondition=%?([\w.\-]+)"),
    "to_apply": re.compile(r"\bto_apply=%?([\w.\-]+)"),
    "calls": re.compile(r"\bcalls=%?([\w.\-]+)"),
    "true": re.compile(r"\btrue_computation=%?([\w.\-]+)"),
    "false": re.compile(r"\bfalse_computation=%?([\w.\-]+)"),
    "branches": re.compile(r"\bbranch_computations=\{([^}]*)\}"),
}
_TRIP = re.compile(r'"known_trip_count":\{"n":"(\d+)"')
_BITS = {"pred": 8, "token": 0}
SLICES = frozenset({"dynamic-slice", "gather", "slice"})
"""Opcodes that read a slice of their first operand: they move the slice, not the buffer."""
IN_PLACE = {"dynamic-update-slice": 1, "scatter": 2}
"""Opcodes that update their first operand in place (a replay's write; vmap makes a
dynamic-update-slice a scatter), by the position of the operand that holds the update: they
move the update, not the buffer."""


def _type_bytes(type_str: str) -> float:
    """Bytes of an HLO result type: an array (f32[2,3]{1,0}) or a tuple of them."""
    total = 0.0
    for dtype, dims in _ARRAY.findall(type_str):
        bits = _BITS.get(dtype)
        if bits is None:
            digits = re.search(r"(\d+)", dtype)
            bits = int(digits.group(1)) if digits else 32
        total += math.prod(int(d) for d in dims.split(",") if d) * bits / 8
    return total


@dataclasses.dataclass(frozen=True)
class Instruction:
    name: str
    type: str  # the result's type, as printed
    opcode: str
    operands: tuple[str, ...]
    line: str  # the whole line: attributes (called computations, trip counts) are read from it

    @property
    def bytes(self) -> float:
        return _type_bytes(self.type)


def _split_instruction(line: str) -> Instruction:
    name, rhs = _NAME.match(line).groups()
    rhs = rhs.lstrip()
    if rhs.startswith("("):  # a tuple type: up to its closing parenthesis
        depth = 0
        for i, ch in enumerate(rhs):
            depth += {"(": 1, ")": -1}.get(ch, 0)
            if depth == 0:
                type_str, rest = rhs[: i + 1], rhs[i + 1 :]
                break
    else:
        type_str, _, rest = rhs.partition(" ")
    opcode, _, args = rest.lstrip().partition("(")
    depth, current, operands = 0, "", []
    for ch in args:  # the operands: up to the parenthesis that closes them
        if ch in "({[":
            depth += 1
        elif ch in ")}]":
            if depth == 0:
                break
            depth -= 1
        if ch == "," and depth == 0:
            operands.append(current)
            current = ""
        else:
            current += ch
    operands.append(current)
    names = tuple(o.strip().split()[-1].lstrip("%") for o in operands if o.strip())
    return Instruction(name, type_str, opcode.strip(), names, line)


def parse(text: str) -> tuple[dict[str, list[Instruction]], str]:
    """({computation: its instructions}, the entry computation's name) of an HLO module."""
    comps: dict[str, list[Instruction]] = {}
    entry, current = None, None
    for line in text.splitlines():
        if current is None:
            m = _HEADER.match(line)
            if m and not line.startswith("HloModule"):
                current = m.group(1)
                comps[current] = []
                if line.startswith("ENTRY"):
                    entry = current
        elif line.strip() == "}":
            current = None
        elif _NAME.match(line) and not line.lstrip().startswith("//"):
            comps[current].append(_split_instruction(line))
    if entry is None:
        raise ValueError("no ENTRY computation in this HLO text")
    return comps, entry


def _called(ins: Instruction, key: str) -> list[str]:
    m = _CALLED[key].search(ins.line)
    if not m:
        return []
    if key == "branches":
        return [n.strip().lstrip("%") for n in m.group(1).split(",") if n.strip()]
    return [m.group(1)]


def _fusion_bytes(ins: Instruction, defs: dict[str, Instruction], fused: list[Instruction]):
    """Bytes a fusion kernel moves: each operand read whole, unless the fused computation only
    slices it (then the slices), and its result written whole, unless the fused root updates a
    parameter in place (then the update)."""
    by_name = {i.name: i for i in fused}
    params = {}  # parameter(k) -> the fused instruction's name
    for i in fused:
        if i.opcode == "parameter":
            params[int(i.operands[0])] = i.name
    users: dict[str, list[Instruction]] = {}
    for i in fused:
        for o in i.operands:
            users.setdefault(o, []).append(i)
    root = next((i for i in fused if i.line.lstrip().startswith("ROOT")), fused[-1])
    roots = (
        [by_name[o] for o in root.operands if o in by_name] if root.opcode == "tuple" else [root]
    )
    in_place = {r.operands[0] for r in roots if r.opcode in IN_PLACE}
    total = 0.0
    for k, operand in enumerate(ins.operands):
        p = params.get(k)
        uses = users.get(p, [])
        if p in in_place:
            continue  # the buffer updated in place: only the update moves (below)
        if uses and all(u.opcode in SLICES and u.operands[0] == p for u in uses):
            total += sum(u.bytes for u in uses)
        else:
            total += defs[operand].bytes if operand in defs else 0.0
    for r in roots:
        if r.opcode in IN_PLACE:
            update = r.operands[IN_PLACE[r.opcode]]
            total += by_name[update].bytes if update in by_name else 0.0
        else:
            total += r.bytes
    return total


def kernel_bytes(ins: Instruction, defs: dict[str, Instruction], comps: dict) -> float:
    """Bytes one kernel `ins` reads and writes (`defs`: its computation's instructions by name,
    `comps`: the module's computations)."""
    fused = _called(ins, "calls")
    if ins.opcode == "fusion" and fused and fused[0] in comps:
        return _fusion_bytes(ins, defs, comps[fused[0]])
    if ins.opcode in IN_PLACE:
        update = ins.operands[IN_PLACE[ins.opcode]]
        return 2 * defs[update].bytes if update in defs else 0.0
    if ins.opcode in SLICES:
        return 2 * ins.bytes
    return ins.bytes + sum(defs[o].bytes for o in ins.operands if o in defs)


def kernels(text: str, dearest: int = 0) -> dict:
    """What one call of the optimised HLO module `text` launches and moves: `launches` (kernel
    launches), `bytes` (what they read and write) and `trip_counts_known` (whether every loop's
    trip count was known). Each instruction of a computation that runs on its own (the entry,
    loop bodies and conditions, branches, calls) is one launch, except FREE ones; a fusion or a
    custom call is one launch whatever it computes. A while loop counts its body and condition
    trip-count times, plus the final condition; a loop of unknown trip count counts once. A
    conditional counts its dearest branch. With `dearest`, also `dearest`: that many of the
    kernels that move the most bytes, from the same walk (dearest_kernels)."""
    comps, entry = parse(text)
    rows: dict[str, dict] = {}

    def op_name(ins: Instruction):
        """The fusion's own metadata, else its fused computation's (the root's first)."""
        fused = _called(ins, "calls")
        lines = (
            [ins.line] + [i.line for i in comps.get(fused[0], [])[::-1]] if fused else [ins.line]
        )
        return next((m for m in map(_OP_NAME.search, lines) if m), None)

    def visit(ins: Instruction, trips: float, nbytes: float) -> None:
        m = op_name(ins)
        row = rows.setdefault(
            ins.name,
            {"kernel": ins.name, "opcode": ins.opcode, "type": ins.type[:80],
             "op_name": m.group(1)[-120:] if m else "", "bytes": 0.0, "launches": 0.0},
        )  # fmt: skip
        row["bytes"] += trips * nbytes
        row["launches"] += trips

    walk = _Walk(comps, visit)
    launches, moved = walk.count(entry, visited=bool(dearest))
    out = {"launches": launches, "bytes": moved, "trip_counts_known": walk.known}
    if dearest:
        out["dearest"] = sorted(rows.values(), key=lambda r: -r["bytes"])[:dearest]
    return out


def dearest_kernels(text: str, top: int = 20) -> list[dict]:
    """The `top` kernels of `text` (as `kernels` counts them) that move the most bytes in one
    call, each with its bytes and launches summed over the trips of the loops around it, its
    opcode, result type and the JAX op it came from (its metadata's op_name): where a
    bandwidth-bound row's bytes go, so what a faster program would have to cut."""
    return kernels(text, dearest=top)["dearest"]


_OP_NAME = re.compile(r'op_name="([^"]*)"')


class _Walk:
    """`kernels`' walk of a module's computations: count(name) is (launches, bytes) of one run of
    computation `name`, memoised; with visited=True it also calls visit(instruction, trips,
    bytes) for each kernel it counts, `trips` the runs of it that one run of `name` makes."""

    def __init__(self, comps: dict, visit: Callable | None = None):
        self.comps, self.visit, self.known = comps, visit, True
        self.memo: dict[str, tuple[int, float]] = {}

    def count(self, name: str, visited: bool = False, trips: float = 1.0) -> tuple[int, float]:
        if name in self.memo and not visited:
            return self.memo[name]
        launches, moved = 0, 0.0
        defs = {i.name: i for i in self.comps[name]}
        for ins in self.comps[name]:
            op = ins.opcode
            if op in FREE:
                continue
            if op == "while":
                m = _TRIP.search(ins.line)
                if m is None:
                    self.known = False
                trip = int(m.group(1)) if m else 1
                (body,), (cond,) = _called(ins, "body"), _called(ins, "condition")
                lb, bb = self.count(body, visited, trips * trip)
                lc, bc = self.count(cond, visited, trips * (trip + 1))
                launches += trip * (lb + lc) + lc
                moved += trip * (bb + bc) + bc
            elif op == "conditional":
                names = _called(ins, "branches") or _called(ins, "true") + _called(ins, "false")
                dearest = max(names, key=lambda b: self.count(b)[::-1])
                lb, bb = self.count(dearest, visited, trips)
                launches, moved = launches + lb, moved + bb
            elif op == "call":
                for c in _called(ins, "to_apply"):
                    lc, bc = self.count(c, visited, trips)
                    launches, moved = launches + lc, moved + bc
            else:
                nbytes = kernel_bytes(ins, defs, self.comps)
                launches += 1
                moved += nbytes
                if visited:
                    self.visit(ins, trips, nbytes)
        self.memo[name] = (launches, moved)
        return launches, moved


def flops(fn: Callable, *args) -> float:
    """FLOPs of one call of fn on args: its matmuls and convolutions, 2 x output elements x
    contraction size each (padding taps counted, an input-dilated convolution's taps on its
    holes not), times the trip count of every scan and fori_loop around them (a while loop of
    unknown trip count once; a cond its dearest branch); a Pallas kernel's matmuls times its
    grid's programs (vmap's axis among them), which XLA's cost analysis does not count."""
    # A jaxpr already traced (bench_train's episode program: tracing it again costs seconds).
    closed = fn if isinstance(fn, jax.extend.core.ClosedJaxpr) else jax.make_jaxpr(fn)(*args)

    def of(jaxpr) -> float:
        total = 0.0
        for eqn in jaxpr.eqns:
            prim, params = eqn.primitive.name, eqn.params
            if prim == "dot_general":
                (lc, _), _ = params["dimension_numbers"]
                lhs = eqn.invars[0].aval.shape
                k = math.prod(lhs[d] for d in lc)
                total += 2.0 * k * math.prod(eqn.outvars[0].aval.shape)
            elif prim == "conv_general_dilated":
                rhs = eqn.invars[1].aval.shape
                spec = params["dimension_numbers"].rhs_spec  # (out, in, spatial...)
                window = math.prod(rhs[d] for d in spec[2:])
                cin = rhs[spec[1]]
                # An input-dilated convolution (the gradient of a strided one) multiplies the
                # holes by zero: of each window, 1 / prod(dilation) of the taps land on input.
                holes = math.prod(params["lhs_dilation"])
                total += 2.0 * window * cin * math.prod(eqn.outvars[0].aval.shape) / holes
            elif prim == "scan":
                total += params["length"] * of(params["jaxpr"].jaxpr)
            elif prim == "while":
                total += of(params["body_jaxpr"].jaxpr) + of(params["cond_jaxpr"].jaxpr)
            elif prim == "cond":
                total += max(of(b.jaxpr) for b in params["branches"])
            elif prim == "pallas_call":  # its kernel's body once a program, for every program
                total += math.prod(params["grid_mapping"].grid) * of(params["jaxpr"])
            else:
                for sub in _subjaxprs(params):
                    total += of(sub)
        return total

    return of(closed.jaxpr)


def _subjaxprs(params: dict) -> list:
    """The jaxprs inside an equation's params (pjit, remat, custom_jvp/vjp, shard_map, ...)."""
    out = []
    for v in params.values():
        for x in v if isinstance(v, (tuple, list)) else (v,):
            if hasattr(x, "eqns"):
                out.append(x)
            elif hasattr(x, "jaxpr") and hasattr(x.jaxpr, "eqns"):
                out.append(x.jaxpr)
    return out


def median_time(fn, *args, repeats: int) -> float:
    """Median seconds of `repeats` calls of fn on args (compiled: no tracing in the timings),
    after one warm-up call, each waited for with block_until_ready."""
    jax.block_until_ready(fn(*args))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def stream_probe(mib: int, passes: int):
    """The bandwidth probe: `passes` elementwise passes (x * 0.5 + 1) over `mib` MiB of float32,
    one a loop iteration (one pass: no loop). Returns (compiled, its argument, the bytes it
    moves as `kernels` counts them: each pass reads and writes every byte once, and the loop
    adds one copy of the argument into its buffer), so that the bandwidth the floors divide by
    and the bytes they count are counted one way."""
    n = mib * 2**20 // 4
    x = jnp.ones((n,), jnp.float32)

    def sweep(v):
        if passes == 1:
            return v * 0.5 + 1.0
        return jax.lax.fori_loop(0, passes, lambda i, u: u * 0.5 + 1.0, v)

    fn = jax.jit(sweep).lower(x).compile()
    return fn, x, kernels(fn.as_text())["bytes"]


def machine_limits(
    matmul_flops: dict[str, float], bandwidth_mib: int = 256, passes: int = 16
) -> dict:
    """The three rates a floor divides by, measured here: `matmul_flops` (FLOP/s by compute
    dtype name, as bench measured them), memory bandwidth (`passes` elementwise passes over
    `bandwidth_mib` of float32 in one loop: each reads and writes every byte once) and the
    latency of one kernel launch (a 2000-step loop of a one-element update, divided by its
    kernels as `kernels` counts them: loop overhead included, as in our programs' scans).

    The passes run in one call so that the call's own costs (dispatch, the wait, a fresh
    output buffer) are paid once: one pass a call measured 1.1-1.2 TB/s on an H200 (2026-12-21),
    a quarter of its 4.8 TB/s, which made every bandwidth floor 3-4x too lenient. That
    one-call figure is kept as `bandwidth_one_call_bytes_per_s` for comparison."""
    looped, x, nbytes = stream_probe(bandwidth_mib, passes)
    one, _, one_bytes = stream_probe(bandwidth_mib, 1)
    bandwidth = nbytes / median_time(looped, x, repeats=5)
    one_call = one_bytes / median_time(one, x, repeats=10)

    steps = 2000

    def chain(v):
        return jax.lax.fori_loop(0, steps, lambda i, u: u * 0.999 + 1.0, v)

    one = jnp.ones((1,), jnp.float32)
    loop = jax.jit(chain).lower(one).compile()
    launches = kernels(loop.as_text())["launches"]
    latency = median_time(loop, one, repeats=5) / max(launches, 1)
    return {
        "matmul_flops_per_s": dict(matmul_flops),
        "bandwidth_bytes_per_s": bandwidth,
        "bandwidth_one_call_bytes_per_s": one_call,
        "launch_latency_s": latency,
        "launches_in_latency_probe": launches,
    }


def floor(flops: float, nbytes: float, launches: int, limits: dict, dtype: str) -> dict:
    """The floor of a program of `flops`, `nbytes` and `launches` under `limits`
    (machine_limits), with the matmul rate of `dtype` (float32 where that dtype was not
    measured): each bound's seconds, the floor, and which bound it is."""
    rates = limits["matmul_flops_per_s"]
    rate = rates.get(dtype, rates.get("float32"))
    bounds = {
        "compute": flops / rate,
        "bandwidth": nbytes / limits["bandwidth_bytes_per_s"],
        "latency": launches * limits["launch_latency_s"],
    }
    known = {k: v for k, v in bounds.items() if v == v}  # NaN: that count was not available
    bound = max(known, key=known.get)
    return {
        **{f"floor_{k}_s": v for k, v in bounds.items()},
        "floor_s": known[bound],
        "bound": bound,
    }


def row_floor(
    compiled: Any,
    fn: Callable,
    args: tuple,
    seconds: float,
    limits: dict | None,
    dtype: str = "float32",
    dearest: int = 0,
) -> dict:
    """What a bench row adds for its floor: FLOPs of fn on args, bytes and kernel launches of
    one call of `compiled` (fn compiled on args), the floor, and the row's time (`seconds` a
    call) as a multiple of it; with `dearest`, that many of the call's kernels that move the
    most bytes (dearest_kernels). Nothing without `limits` (a suite that did not measure them)."""
    if limits is None:
        return {}
    try:
        k = kernels(compiled.as_text(), dearest)
        n = flops(fn, *args)
        f = floor(n, k["bytes"], k["launches"], limits, dtype)
        top = {"dearest_kernels": k["dearest"]} if dearest else {}
    except Exception as e:  # a floor we cannot read must not cost the row (or the GPU run)
        return {"floor_error": f"{type(e).__name__}: {e}"}
    return {
        "floor_gflop": n / 1e9,
        "floor_gbytes": k["bytes"] / 1e9,
        "kernels": k["launches"],
        "trip_counts_known": k["trip_counts_known"],
        **f,
        "x_floor": seconds / f["floor_s"],
        **top,
    }


def kernel_profile(
    fn, *args, calls: int = 10, top: int = 25, trace_dir: str | None = None, carry: bool = False
):
    """Where `calls` calls of fn (compiled) on args spend their device time: jax.profiler's trace
    of them, summed per event name on each device line of the trace (on the H200 of 2026-12-23
    one: its compute stream, the CUDA kernels by name). Returns {thread: {"us": total
    microseconds a call, "events": events a call, "busy_us": the union of the line's events a
    call (events that overlap counted once), "span_us": first start to last end over the calls,
    a call, "top": [[name, us a call, count a call], ...]}} for the device's threads (the host's
    when there is no device process: a CPU), `top` names each, dearest first. span - busy is the
    time the line sat idle between the calls' first and last event (waiting on launches, the
    host, or another line). `carry`: fn is a step that donates its first argument and returns
    (its next value, anything): each call runs on the last call's output (an episode of
    runs.episode_fn). The trace is Perfetto's JSON, read without TensorBoard."""

    def call(args):
        out = fn(*args)
        jax.block_until_ready(out)
        return (out[0], *args[1:]) if carry else args

    args = call(args)
    root = trace_dir or tempfile.mkdtemp(prefix="cmc_profile_")
    with jax.profiler.trace(root, create_perfetto_trace=True):
        for _ in range(calls):
            args = call(args)
    paths = sorted(glob.glob(f"{root}/**/*.trace.json.gz", recursive=True), key=os.path.getmtime)
    if not paths:
        raise RuntimeError(f"jax.profiler wrote no Perfetto trace under {root}")
    with gzip.open(paths[-1]) as f:
        data = json.load(f)
    events = data["traceEvents"] if isinstance(data, dict) else data
    procs, threads = {}, {}
    for e in events:
        if e.get("ph") == "M" and e.get("name") == "process_name":
            procs[e["pid"]] = e["args"]["name"]
        elif e.get("ph") == "M" and e.get("name") == "thread_name":
            threads[(e["pid"], e["tid"])] = e["args"]["name"]
    device = {p for p, n in procs.items() if "/device:" in n}
    keep = device or set(procs)
    us, count = collections.Counter(), collections.Counter()
    spans = collections.defaultdict(list)
    for e in events:
        if e.get("ph") == "X" and e.get("pid") in keep:
            line = f"{procs[e['pid']]} {threads.get((e['pid'], e.get('tid')), e.get('tid'))}"
            dur = float(e.get("dur", 0.0))
            us[(line, e["name"])] += dur
            count[(line, e["name"])] += 1
            spans[line].append((float(e["ts"]), float(e["ts"]) + dur))
    out: dict = {}
    for (line, name), t in us.most_common():
        row = out.setdefault(line, {"us": 0.0, "events": 0.0, "top": []})
        row["us"] += t / calls
        row["events"] += count[(line, name)] / calls
        if len(row["top"]) < top:
            row["top"].append([name, t / calls, count[(line, name)] / calls])
    for line, row in out.items():
        intervals = sorted(spans[line])
        busy, end = 0.0, -math.inf
        for a, b in intervals:
            busy += max(0.0, b - max(a, end))
            end = max(end, b)
        row["busy_us"] = busy / calls
        row["span_us"] = (end - intervals[0][0]) / calls
    return out
