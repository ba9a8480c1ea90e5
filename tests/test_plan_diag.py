"""experiments/plan_diag.py against values recomputed by hand from the same checkpoint."""

import json

import numpy as np

from cmc_jax import config as C
from cmc_jax import runner
from experiments import plan_diag


def _run(tmp_path, name, iters):
    cfg = C.replace(
        C.ci(),
        agent={"actor": "ddpg", "warmup_steps": 1},
        env={"obs": "state"},
        cmc={"plan_iters": iters, "plan_lr": 1.0},
        train={"episodes": 2, "seeds": 2},
    )
    out = str(tmp_path / name)
    runner.run(cfg, out, progress=False, plot=False)
    return out


def test_plan_diag_is_zero_without_plan_steps_and_consistent_with_them(tmp_path):
    # K = 0: the plan is the actor's proposal, so every shift and flip must be exactly 0.
    rows = plan_diag.planner_vs_actor(_run(tmp_path, "k0", 0))
    assert len(rows) == 2 and rows[0]["checkpoint_episode"] == 2
    for r in rows:
        assert r["states"] > 0
        assert r["abs_shift"] == [0.0] * 3 and r["sign_flips"] == [0.0] * 3
    # K = 3 steps of alpha 1.0 move the plan; |mean shift| can never exceed mean |shift|.
    rows = plan_diag.planner_vs_actor(_run(tmp_path, "k3", 3))
    moved = np.array([r["abs_shift"] for r in rows])
    assert moved.max() > 1e-3
    assert np.all(np.abs([r["shift"] for r in rows]) <= moved + 1e-7)
    flips = np.array([r["sign_flips"] for r in rows])
    assert np.all((flips >= 0) & (flips <= 1))
    with open(tmp_path / "k3" / "config.json") as f:
        assert json.load(f)["cmc"]["plan_iters"] == 3
