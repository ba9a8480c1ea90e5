"""experiments/ablations.py: each comparison over the episodes both runs have, from metrics.csv."""

import csv
import os

import pytest

from experiments import ablations


def _run(d, episodes, success, reward=None):
    """Fake metrics: success(e) per seed; the episode reward reward(e) per seed, else the success
    (sparse reach: +1 on success, 0 else)."""
    os.makedirs(d)
    with open(os.path.join(d, "metrics.csv"), "w", newline="") as f:
        w = csv.writer(f)
        cols = ["episode", "seed", "success", "return_ext", "planner_fraction", "plan_shift"]
        w.writerow([*cols, "r_int_abs"])
        for e in range(1, episodes + 1):
            rewards = success(e) if reward is None else reward(e)
            for s, (x, r) in enumerate(zip(success(e), rewards, strict=True)):
                w.writerow([e, s, x, r, 0.5, 0.1, 0.2])


def test_a_comparison_uses_the_episodes_both_runs_have(tmp_path, monkeypatch):
    root = str(tmp_path)
    # The run: success 1 in its first 50 episodes; the baseline: 0 for 50, then 1 for 50 more.
    _run(os.path.join(root, "a"), 50, lambda e: (1.0, 1.0))
    _run(os.path.join(root, "b"), 100, lambda e: (0.0, 0.0) if e <= 50 else (1.0, 1.0))
    comparisons = (("a vs b", "a", "b"), ("missing", "a", "c"))
    monkeypatch.setattr(ablations, "_comparisons", lambda setting: comparisons)
    md, done = ablations.table(root)
    rows = md.splitlines()[2:]
    assert len(rows) == 1 and len(done) == 1  # the comparison without its baseline is left out
    cells = [c.strip() for c in rows[0].split("|")[1:-1]]
    # Over episodes 1-50 (the last 5 of them), not the baseline's last 10 of 100 (all 1s).
    assert cells[1].startswith("1.000") and cells[2].startswith("0.000")
    assert cells[3].startswith("+1.000") and cells[-1] == "50 / 50"
    # 2 + 2 seeds, all the run's above all the baseline's: 1 of the 6 splits.
    assert cells[4] == "0.167"
    assert cells[5] == "1.000 / 0.000 (0.167)"  # the episode reward, here the success


@pytest.mark.parametrize("setting", ["grasp_sparse", "paper_grasp_sparse"])
def test_sparse_grasp_reports_the_reward_and_the_toppled_share(tmp_path, monkeypatch, setting):
    root = str(tmp_path)
    # The run never succeeds and never topples (reward 0); the baseline succeeds in a quarter
    # of its episodes and topples the glass (reward -1) in half of them.
    _run(os.path.join(root, "a"), 40, lambda e: (0.0, 0.0))
    pattern = lambda e: [(1.0, 0.0), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0)][e % 4]  # noqa: E731
    reward = lambda e: [(1.0, -1.0), (-1.0, 0.0), (0.0, -1.0), (0.0, 0.0)][e % 4]  # noqa: E731
    _run(os.path.join(root, "b"), 40, pattern, reward)
    monkeypatch.setattr(ablations, "_comparisons", lambda setting: (("a vs b", "a", "b"),))
    md, _ = ablations.table(root, setting)
    assert "toppled, run / baseline" in md.splitlines()[0]
    cells = [c.strip() for c in md.splitlines()[2].split("|")[1:-1]]
    # The last 5 episodes (36..40: e % 4 = 0, 1, 2, 3, 0): seed 0 gets rewards 1 -1 0 0 1, seed
    # 1 gets -1 0 -1 0 -1; the baseline's mean reward (0.2 - 0.6) / 2 = -0.2, topples 0.4. Of
    # the 6 splits of {0, 0, 0.2, -0.6}, the observed one and the two {0, 0.2} give >= +0.2.
    assert cells[5] == "0.000 / -0.200 (0.500)", cells[5]
    assert cells[6] == "0.000 / 0.400", cells[6]


def test_pooled_runs_put_their_seeds_side_by_side_over_the_episodes_all_have(tmp_path, monkeypatch):
    root = str(tmp_path)
    _run(os.path.join(root, "a1"), 60, lambda e: (1.0, 1.0))
    _run(os.path.join(root, "a2"), 50, lambda e: (0.0, 1.0) if e <= 50 else (9.0, 9.0))
    _run(os.path.join(root, "b1"), 50, lambda e: (0.0, 0.0))
    _run(os.path.join(root, "b2"), 80, lambda e: (0.0, 0.0) if e <= 50 else (1.0, 1.0))
    comparisons = (("pooled", ("a1", "a2"), ("b1", "b2")), ("one missing", ("a1", "a3"), "b1"))
    monkeypatch.setattr(ablations, "_comparisons", lambda setting: comparisons)
    md, done = ablations.table(root)
    rows = md.splitlines()[2:]
    assert len(rows) == 1 and len(done) == 1  # a pool with a missing member is left out
    cells = [c.strip() for c in rows[0].split("|")[1:-1]]
    # Four seeds a side, over episodes 1-50: the run's 1 1 0 1, the baseline's 0 0 0 0.
    assert cells[1] == "0.750 (1.00 1.00 0.00 1.00)", cells[1]
    assert cells[2] == "0.000 (0.00 0.00 0.00 0.00)", cells[2]
    assert cells[-1] == "50 / 50"
    # Exact p: of the C(8, 4) = 70 splits of the pooled 1 1 1 0 0 0 0 0, those whose run side
    # holds all three 1s (5 of them) reach the difference 0.75.
    assert cells[4] == f"{5 / 70:.3f}", cells[4]
    ablations.figure(done, os.path.join(root, "f.png"))
    assert os.path.getsize(os.path.join(root, "f.png")) > 0
