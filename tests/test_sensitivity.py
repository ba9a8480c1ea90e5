"""experiments.sensitivity: tune a sweep, pick, run fresh seeds, report (tiny configs); fresh
seeds run ahead of the pick give the same runs and the same report."""

import json
import os
import shutil

import pytest

from cmc_jax import config as C
from cmc_jax import plotting, runner
from experiments import sensitivity as S


def test_study_tunes_picks_runs_fresh_seeds_and_reports_and_the_same_runs_ahead(
    tmp_path, monkeypatch
):
    real = S.base_config

    def tiny(preset, task, episodes, algo="cacla+cmc"):
        cfg = C.tiny(real(preset, task, episodes, algo))
        return C.replace(cfg, train={"episodes": episodes, "seeds": 2, "episodes_per_chunk": 2})

    monkeypatch.setattr(S, "base_config", tiny)
    monkeypatch.setattr(S, "SEEDS", 2)
    monkeypatch.setitem(S.VALUES, "authors", (1e-3, 10.0))
    root, results = str(tmp_path / "root"), str(tmp_path / "results")
    os.makedirs(results)
    argv = ["--preset", "authors", "--task", "reach", "--episodes", "4", "--no-progress"]
    argv += ["--root", root, "--results", results]
    S.main(argv)
    study = S.study_dir(root, "authors", "reach")
    tune = os.path.join(study, "tune")
    assert [v for v, _ in S.variant_dirs(tune)] == [1e-3, 10.0]
    alpha = S.pick(tune)
    assert alpha in (1e-3, 10.0)
    # Stage 3 is one program: both algos at the pick, on the fresh seeds.
    fresh = S.fresh_dirs(study, alpha)
    assert sorted(fresh) == ["cacla", "cacla+cmc"]
    for algo, d in fresh.items():
        assert d == os.path.join(study, "fresh", algo, f"plan_lr={alpha:g}")
        assert S.tail_stats(d)["episodes"] == 4
        with open(os.path.join(d, "config.json")) as f:
            cfg = runner.config_from_dict(json.load(f))
        assert cfg.train.seed == S.FRESH_SEED and cfg.cmc.plan_lr == alpha
        assert cfg.cmc.enabled == (algo == "cacla+cmc")
    md_path = os.path.join(results, "sensitivity_authors_reach.md")
    with open(md_path) as f:
        md = f.read()
    assert "| 0.001 |" in md and "| 10 |" in md and "Fresh seeds" in md and f"**{alpha:g}**" in md
    assert "ran ahead" not in md
    assert os.path.getsize(os.path.join(results, "sensitivity_authors_reach.png")) > 10_000
    # --no-run regenerates the same report from the metrics on disk.
    S.main([*argv, "--no-run"])
    with open(md_path) as f:
        assert f.read() == md

    # The same fresh runs made ahead of the pick (the same program: nothing new to compile) are
    # the same rows, and a study that finds its pick among them runs no stage 3 of its own.
    S.main([*argv, "--ahead", f"{alpha:g}"])
    ahead = os.path.join(study, "fresh_ahead")
    for algo, d in fresh.items():
        a = plotting.read_rows(d)
        b = plotting.read_rows(os.path.join(ahead, algo, f"plan_lr={alpha:g}"))
        assert len(a) == len(b) == 8
        for ra, rb in zip(a, b, strict=True):
            ra.pop("wall_s"), rb.pop("wall_s")
            assert ra == rb, (algo, ra, rb)
    fresh_line = [x for x in md.splitlines() if x.startswith("Fresh seeds")]
    shutil.rmtree(os.path.join(study, "fresh"))
    S.main(argv)
    assert not os.path.exists(os.path.join(study, "fresh"))
    with open(md_path) as f:
        md_ahead = f.read()
    assert "ran ahead of the pick" in md_ahead and f"candidates {alpha:g};" in md_ahead
    assert [x for x in md_ahead.splitlines() if x.startswith("Fresh seeds")] == fresh_line
    with pytest.raises(SystemExit, match="ran ahead for"):
        S.main([*argv, "--ahead", "0.5"])
