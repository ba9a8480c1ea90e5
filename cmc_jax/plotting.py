"""Learning curves in the style of the paper's Figs. 5 and 8 (reward) and Fig. 9 (model error)."""

from __future__ import annotations

import csv
import gzip
import json
import os
from collections.abc import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from cmc_jax import config as C  # noqa: E402


def metrics_path(run_dir: str) -> str | None:
    """A run's metrics.csv, or the metrics.csv.gz a finished run is committed as (10K episodes x
    5 seeds are ~8 MB of text, ~1 MB gzipped); None when it has neither."""
    for name in ("metrics.csv", "metrics.csv.gz"):
        path = os.path.join(run_dir, name)
        if os.path.exists(path):
            return path
    return None


def run_device(run_dir: str) -> str | None:
    """The device a run trained on, as its run_info.json recorded it ("cpu", "NVIDIA H200");
    None for a run without one."""
    try:
        with open(os.path.join(run_dir, "run_info.json")) as f:
            return json.load(f)["device"]
    except FileNotFoundError:
        return None


def compact_metrics(run_dir: str, digits: int = 4) -> str:
    """Rewrite a finished run's metrics.csv as metrics.csv.gz with `digits` significant digits
    (10K episodes x 5 seeds: 11.5 MB of text -> 1.5 MB), the form results/ commits long runs in;
    load_run reads it the same. Returns the new path; the csv is removed."""
    src = os.path.join(run_dir, "metrics.csv")
    with open(src, newline="") as f:
        rows = list(csv.reader(f))
    dst = src + ".gz"
    with gzip.open(dst, "wt", newline="") as f:
        w = csv.writer(f)
        w.writerow(rows[0])
        ints = [k in ("episode", "seed") for k in rows[0]]
        for r in rows[1:]:
            w.writerow(
                [x if i else format(float(x), f".{digits}g") for x, i in zip(r, ints, strict=True)]
            )
    os.remove(src)
    return dst


def read_rows(run_dir: str) -> list[dict] | None:
    """The rows of a run's metrics.csv (or metrics.csv.gz), as strings; None when it has
    neither."""
    path = metrics_path(run_dir)
    if path is None:
        return None
    with gzip.open(path, "rt", newline="") if path.endswith(".gz") else open(path, newline="") as f:
        return list(csv.DictReader(f))


def load_run(run_dir: str) -> dict:
    """metrics.csv (or metrics.csv.gz) of a run as arrays [episodes, seeds] per column, plus its
    label."""
    rows = read_rows(run_dir)
    if rows is None:
        raise FileNotFoundError(f"{run_dir} has no metrics.csv")
    if not rows:
        raise ValueError(f"{run_dir}/metrics.csv has no rows yet")
    episodes = sorted({int(r["episode"]) for r in rows})
    seeds = sorted({int(r["seed"]) for r in rows})
    ei = {e: i for i, e in enumerate(episodes)}
    cols = [k for k in rows[0] if k not in ("episode", "seed")]
    data = {k: np.full((len(episodes), len(seeds)), np.nan) for k in cols}
    for r in rows:
        for k in cols:
            data[k][ei[int(r["episode"])], int(r["seed"])] = float(r[k])
    label = os.path.basename(os.path.normpath(run_dir))
    cfg_path = os.path.join(run_dir, "config.json")
    uses_cmc = False
    if os.path.exists(cfg_path):
        with open(cfg_path) as f:
            cfg = json.load(f)
        if "algo" in cfg["agent"]:  # written before agent.actor and cmc.enabled split it in two
            cfg = C.algo_fields(cfg["agent"]["algo"])
        uses_cmc = cfg["cmc"]["enabled"]
        label = C.shortcut_name(cfg["agent"]["actor"], uses_cmc).upper()
    return {"episodes": np.array(episodes), "data": data, "label": label, "cmc": uses_cmc}


def smooth(x: np.ndarray, window: int) -> np.ndarray:
    """Trailing moving average along axis 0 (the first window-1 points average what exists)."""
    if window <= 1:
        return x
    c = np.cumsum(np.nan_to_num(x), axis=0)
    c = np.concatenate([np.zeros_like(c[:1]), c], axis=0)
    n = np.arange(1, len(x) + 1)
    lo = np.maximum(n - window, 0)
    counts = (n - lo)[:, None] if x.ndim == 2 else n - lo
    return (c[n] - c[lo]) / counts


def _band(ax, episodes, values, label, window, color=None, alpha=0.2):
    """Mean over seeds with a shaded +-1 std band, both smoothed over episodes."""
    sm = smooth(values, window)
    mean, std = sm.mean(axis=1), sm.std(axis=1)
    (line,) = ax.plot(episodes, mean, label=label, lw=1.6, color=color)
    ax.fill_between(episodes, mean - std, mean + std, color=line.get_color(), alpha=alpha, lw=0)


MANY_RUNS = 10
"""More runs than this in one figure: one legend beside the panels."""


def learning_curves(
    run_dirs: Sequence[str],
    out_png: str,
    window: int | None = None,
    labels: Sequence[str] | None = None,
    extra: Sequence[str] = (),
) -> str:
    """Episode extrinsic reward and success rate per algo (mean +- std over seeds), and the
    normalised latent-model error (Fig. 9) of the runs that used CMC. `labels` replace the algo
    names (for runs of one algo that differ in a setting); `extra` adds one panel per named
    metrics.csv column (e.g. plan_shift, r_int)."""
    runs = [load_run(d) for d in run_dirs]
    if labels is not None:
        if len(labels) != len(runs):
            raise ValueError(f"{len(labels)} labels for {len(runs)} runs")
        for r, label in zip(runs, labels, strict=True):
            r["label"] = label
    for k in extra:
        if k not in runs[0]["data"]:
            raise ValueError(f"no column {k!r} in metrics.csv; have {sorted(runs[0]['data'])}")
    any_cmc = any(r["cmc"] for r in runs)
    ncols = (3 if any_cmc else 2) + len(extra)
    # A sweep of many points (a one-program study: 32) gets one legend beside the panels, not
    # one in each, and colours that stay distinct past matplotlib's ten.
    many = len(runs) > MANY_RUNS
    height = 3.6 if not many else max(3.6, 0.16 * len(runs) / (1 + len(runs) // 40))
    fig, axes = plt.subplots(1, ncols, figsize=(4.6 * ncols, height), constrained_layout=True)
    alpha = 0.05 if many else 0.2
    for i, r in enumerate(runs):
        w = window or max(1, len(r["episodes"]) // 25)
        # one colour per run in every panel
        color = plt.cm.turbo(i / max(len(runs) - 1, 1)) if many else f"C{i}"

        def band(ax, values, r=r, w=w, color=color):
            _band(ax, r["episodes"], values, r["label"], w, color, alpha)

        band(axes[0], r["data"]["return_ext"])
        band(axes[1], r["data"]["success"])
        if r["cmc"]:
            err = r["data"]["model_error"]
            lo, hi = np.nanmin(err), np.nanmax(err)
            band(axes[2], (err - lo) / max(hi - lo, 1e-12))
        for j, k in enumerate(extra):
            band(axes[ncols - len(extra) + j], r["data"][k])
    for j, k in enumerate(extra):
        axes[ncols - len(extra) + j].set(xlabel="episode", ylabel=k, title=k)
    seeds = runs[0]["data"]["return_ext"].shape[1]
    axes[0].set(
        xlabel="episode", ylabel="episode extrinsic reward", title=f"reward ({seeds} seeds)"
    )
    axes[1].set(xlabel="episode", ylabel="success rate", title="success", ylim=(-0.05, 1.05))
    if any_cmc:
        axes[2].set(xlabel="episode", ylabel="normalised error", title="latent model error")
    for ax in axes:
        ax.grid(alpha=0.3)
        if not many:
            ax.legend(fontsize=8)
    if many:
        handles, names = axes[0].get_legend_handles_labels()
        fig.legend(handles, names, loc="outside right upper", fontsize=7, ncols=1 + len(runs) // 40)
    os.makedirs(os.path.dirname(os.path.abspath(out_png)), exist_ok=True)
    fig.savefig(out_png, dpi=120)
    plt.close(fig)
    return out_png
