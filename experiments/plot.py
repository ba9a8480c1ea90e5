"""Plot learning curves: `python -m experiments.plot RUN_DIR [RUN_DIR ...] --out FILE.png`."""

from __future__ import annotations

import argparse

from cmc_jax import plotting


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("runs", nargs="+", help="run directories (each with metrics.csv)")
    p.add_argument("--out", required=True, help="PNG to write")
    p.add_argument("--window", type=int, default=None, help="smoothing window in episodes")
    p.add_argument("--labels", default=None, help="comma-separated, one per run (default: algo)")
    p.add_argument("--extra", default="", help="comma-separated metrics.csv columns to add")
    a = p.parse_args(argv)
    labels = a.labels.split(",") if a.labels else None
    extra = [k for k in a.extra.split(",") if k]
    print(plotting.learning_curves(a.runs, a.out, a.window, labels, extra))


if __name__ == "__main__":
    main()
