"""Tests over seeds for the claims the experiments check: seeds are few (5-10) and differ a lot,
so an exact permutation test and a bootstrap interval, both over the per-seed values."""

from __future__ import annotations

import itertools

import numpy as np

FINAL_FRACTION, FINAL_MIN_EPISODES = 0.1, 5


def tail_length(episodes: int) -> int:
    """The episodes a run's final value is read over, in every table of results/: the last 10%,
    at least 5 (10% of a short run is 2 episodes, too few to mean anything)."""
    return min(episodes, max(FINAL_MIN_EPISODES, int(round(episodes * FINAL_FRACTION))))


def permutation_p(a: np.ndarray, b: np.ndarray) -> float:
    """One-sided exact permutation test of mean(a) > mean(b) over all splits of the pooled seeds."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    pooled = np.concatenate([a, b])
    observed = a.mean() - b.mean()
    count = total = 0
    for idx in itertools.combinations(range(len(pooled)), len(a)):
        mask = np.zeros(len(pooled), bool)
        mask[list(idx)] = True
        total += 1
        count += pooled[mask].mean() - pooled[~mask].mean() >= observed - 1e-12
    return count / total


def format_p(p: float) -> str:
    """A p-value for a table: 3 decimals, or 2 significant digits below 0.001 (10 seeds against
    10 can give 1 / C(20, 10) = 5.4e-06, which 3 decimals would print as 0.000)."""
    return f"{p:.3f}" if p >= 1e-3 else f"{p:.1e}"


def bootstrap_ci(
    a: np.ndarray, b: np.ndarray, level: float = 0.95, n: int = 10_000, seed: int = 0
) -> tuple[float, float]:
    """Percentile bootstrap interval of mean(a) - mean(b), resampling the seeds of each group."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    rng = np.random.default_rng(seed)
    da = rng.choice(a, (n, len(a))).mean(axis=1)
    db = rng.choice(b, (n, len(b))).mean(axis=1)
    lo, hi = np.quantile(da - db, [(1 - level) / 2, (1 + level) / 2])
    return float(lo), float(hi)
