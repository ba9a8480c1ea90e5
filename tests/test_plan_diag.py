"""experiments/plan_diag.py against values recomputed by hand from the same checkpoint."""

import json
import shutil

import numpy as np
import pytest

from cmc_jax import config as C
from cmc_jax import runner
from experiments import plan_diag

# test_train's K = 0 run (test_planner_diagnostics_measure_the_plans_change), in the same xdist
# worker: its compiled episode serves both. K shapes only the planner's loop, not what a
# checkpoint holds, so one training run is re-planned here with K = 3 and with K = 0.
K0 = C.replace(
    C.with_algo(C.replace(C.ci(), env={"obs": "state"}, train={"episodes": 2}), "cacla+cmc"),
    cmc={"plan_iters": 0},
)


def _with_cmc(run_dir, dest, **cmc):
    shutil.copytree(run_dir, dest)
    with open(dest / "config.json") as f:
        cfg = json.load(f)
    cfg["cmc"].update(cmc)
    with open(dest / "config.json", "w") as f:
        json.dump(cfg, f)
    return str(dest)


@pytest.mark.xdist_group("ci_state_k0")
def test_plan_diag_is_zero_without_plan_steps_and_consistent_with_them(tmp_path):
    trained = str(tmp_path / "trained")
    runner.run(K0, trained, progress=False, plot=False)
    # K = 3 steps of alpha 1.0 move the plan; |mean shift| can never exceed mean |shift|.
    k3 = _with_cmc(trained, tmp_path / "k3", plan_iters=3, plan_lr=1.0)
    rows = plan_diag.planner_vs_actor(k3)
    assert len(rows) == 2 and rows[0]["checkpoint_episode"] == 2
    moved = np.array([r["abs_shift"] for r in rows])
    assert moved.max() > 1e-3
    assert np.all(np.abs([r["shift"] for r in rows]) <= moved + 1e-7)
    flips = np.array([r["sign_flips"] for r in rows])
    assert np.all((flips >= 0) & (flips <= 1))
    # K = 0 on the same checkpoint: the plan is the actor's proposal, so every shift and flip
    # must be exactly 0, whatever alpha says.
    rows = plan_diag.planner_vs_actor(_with_cmc(trained, tmp_path / "k0", plan_lr=1.0))
    assert len(rows) == 2
    for r in rows:
        assert r["states"] > 0
        assert r["abs_shift"] == [0.0] * 3 and r["sign_flips"] == [0.0] * 3
