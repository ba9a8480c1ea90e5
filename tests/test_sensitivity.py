"""experiments.sensitivity: tune a sweep, pick, run fresh seeds, report (tiny configs)."""

import os

from cmc_jax import config as C
from experiments import sensitivity as S


def test_study_tunes_picks_runs_fresh_seeds_and_reports(tmp_path, monkeypatch):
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
    S.main([*argv, "--root", root, "--results", results])
    study = S.study_dir(root, "authors", "reach")
    tune = os.path.join(study, "tune")
    assert [v for v, _ in S.variant_dirs(tune)] == [1e-3, 10.0]
    alpha = S.pick(tune)
    assert alpha in (1e-3, 10.0)
    for algo in ("cacla+cmc", "cacla"):
        d = os.path.join(study, f"fresh_{algo}")
        assert S.tail_stats(d)["episodes"] == 4
    md_path = os.path.join(results, "sensitivity_authors_reach.md")
    with open(md_path) as f:
        md = f.read()
    assert "| 0.001 |" in md and "| 10 |" in md and "Fresh seeds" in md and f"**{alpha:g}**" in md
    assert os.path.getsize(os.path.join(results, "sensitivity_authors_reach.png")) > 10_000
    # --no-run regenerates the same report from the metrics on disk.
    S.main([*argv, "--root", root, "--results", results, "--no-run"])
    with open(md_path) as f:
        assert f.read() == md
