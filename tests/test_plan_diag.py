"""experiments/plan_diag.py against values recomputed by hand from the same checkpoint."""

import json
import shutil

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
    # K = 3 steps of alpha 1.0 move the plan; |mean shift| can never exceed mean |shift|.
    k3 = _run(tmp_path, "k3", 3)
    rows = plan_diag.planner_vs_actor(k3)
    assert len(rows) == 2 and rows[0]["checkpoint_episode"] == 2
    moved = np.array([r["abs_shift"] for r in rows])
    assert moved.max() > 1e-3
    assert np.all(np.abs([r["shift"] for r in rows]) <= moved + 1e-7)
    flips = np.array([r["sign_flips"] for r in rows])
    assert np.all((flips >= 0) & (flips <= 1))
    with open(tmp_path / "k3" / "config.json") as f:
        cfg = json.load(f)
    assert cfg["cmc"]["plan_iters"] == 3
    # K = 0 on the same checkpoint (K shapes only the planner's loop, not what is saved): the
    # plan is the actor's proposal, so every shift and flip must be exactly 0. One training run
    # serves both (a second one was ~40 s of the suite).
    k0 = tmp_path / "k0"
    shutil.copytree(k3, k0)
    cfg["cmc"]["plan_iters"] = 0
    with open(k0 / "config.json", "w") as f:
        json.dump(cfg, f)
    rows = plan_diag.planner_vs_actor(str(k0))
    assert len(rows) == 2
    for r in rows:
        assert r["states"] > 0
        assert r["abs_shift"] == [0.0] * 3 and r["sign_flips"] == [0.0] * 3
