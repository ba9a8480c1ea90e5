"""Plot learning curves: `python -m experiments.plot RUN_DIR [RUN_DIR ...] --out FILE.png`."""

from __future__ import annotations

import argparse

from cmc_jax import plotting


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("runs", nargs="+", help="run directories (each with metrics.csv)")
    p.add_argument("--out", required=True, help="PNG to write")
    p.add_argument("--window", type=int, default=None, help="smoothing window in episodes")
    a = p.parse_args(argv)
    print(plotting.learning_curves(a.runs, a.out, a.window))


if __name__ == "__main__":
    main()
