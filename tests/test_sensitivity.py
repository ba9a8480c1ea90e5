"""experiments.sensitivity: tune a sweep, pick, run fresh seeds, report (tiny configs); fresh
seeds run ahead of the pick give the same runs and the same report."""

import json
import os
import shutil

import jax
import numpy as np
import pytest

from cmc_jax import config as C
from cmc_jax import plotting, runner, runs, train
from experiments import init_actions
from experiments import sensitivity as S


def test_study_tunes_picks_runs_fresh_seeds_and_reports_and_the_same_runs_ahead(
    tmp_path, monkeypatch
):
    real = S.base_config

    def tiny(preset, task, episodes, algo="cacla+cmc", impl="jax", noise_std=None):
        cfg = C.tiny(real(preset, task, episodes, algo, impl, noise_std))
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

    # The whole study as ONE program (tuning and fresh seeds, both algos, every alpha): its
    # tuning points and the pick's fresh runs are the staged study's rows, and so is the pick.
    one_root = str(tmp_path / "one")
    S.main([*argv[:-4], "--root", one_root, "--results", results, "--one-program"])
    one_study = S.study_dir(one_root, "authors", "reach")
    assert S.tune_dir(one_study) == os.path.join(one_study, S.ONE)
    assert S.pick(S.tune_dir(one_study)) == alpha
    pairs = [
        (d, e)
        for (_, d), (_, e) in zip(
            S.variant_dirs(tune), S.variant_dirs(S.tune_dir(one_study)), strict=True
        )
    ]
    staged = S.fresh_dirs(study, alpha)  # fresh_ahead/'s now (fresh/ was removed above)
    pairs += [(staged[k], S.fresh_dirs(one_study, alpha)[k]) for k in S.ALGOS]
    for d, e in pairs:
        assert os.sep + S.ONE + os.sep in e
        a, b = plotting.read_rows(d), plotting.read_rows(e)
        assert len(a) == len(b) == 8
        for ra, rb in zip(a, b, strict=True):
            for k in ("episode", "seed", "env_steps", "success", "return_ext"):
                assert ra[k] == rb[k], (e, k, ra[k], rb[k])
            for k in ("critic_loss", "actor_loss", "model_loss"):
                x, y = float(ra[k]), float(rb[k])
                assert abs(x - y) <= 1e-5 * max(1.0, abs(x)), (e, k, x, y)
    # CACLA runs at every alpha and never uses it: on the CPU its copies are the same rows.
    copies = [
        plotting.read_rows(S.one_point(S.tune_dir(one_study), seed, "cacla", v))
        for seed in (S.TUNING_SEED, S.FRESH_SEED)
        for v in (1e-3, 10.0)
    ]
    for r in (r for c in copies for r in c):
        r.pop("wall_s")
    assert copies[0] == copies[1] and copies[2] == copies[3] and copies[0] != copies[2]
    with open(md_path) as f:
        md_one = f.read()
    assert "ran as ONE program" in md_one and f"**{alpha:g}**" in md_one
    assert "CACLA on the tuning seeds (the program ran it once per alpha, 2 copies" in md_one
    assert [x for x in md_one.splitlines() if x.startswith("Fresh seeds")] == fresh_line


def _run(d, success_per_seed, episodes=10):
    """A run directory whose every episode has these per-seed successes (other metrics 0)."""
    os.makedirs(d, exist_ok=True)
    cols = ["episode", "seed", *S.REPORT_METRICS, "wall_s"]
    with open(os.path.join(d, "metrics.csv"), "w") as f:
        f.write(",".join(cols) + "\n")
        for e in range(1, episodes + 1):
            for s, x in enumerate(success_per_seed):
                row = {"episode": e, "seed": s, "success": x}
                f.write(",".join(str(row.get(c, 0.0)) for c in cols) + "\n")


def _sweep(d, runs):
    os.makedirs(d, exist_ok=True)
    names = [f"plan_lr={v:g}" for v in runs]
    with open(os.path.join(d, "sweep.json"), "w") as f:
        json.dump({"sweep": {"cmc.plan_lr": list(runs)}, "variants": names}, f)
    for name, success in zip(names, runs.values(), strict=True):
        _run(os.path.join(d, name), success)


def test_a_second_block_pools_the_tuning_seeds_for_the_pick_and_reports_each_fresh_block(
    tmp_path,
):
    out = str(tmp_path)
    # The first block alone picks 2 (0.5 vs 0.3); all four tuning seeds pick 1 (0.45 vs 0.3).
    _sweep(os.path.join(out, "tune"), {1.0: [0.2, 0.4], 2.0: [0.5, 0.5]})
    assert S.second_block_lines(out, os.path.join(out, "tune")) == []  # no second block yet
    _sweep(os.path.join(out, S.SECOND_TUNE), {1.0: [0.6, 0.6], 2.0: [0.1, 0.1]})
    _run(os.path.join(out, "fresh_cacla+cmc"), [0.3, 0.5])
    _run(os.path.join(out, "fresh_cacla"), [0.1, 0.3])
    _run(os.path.join(out, S.SECOND_FRESH.format(algo="cacla+cmc")), [0.4, 0.4])
    _run(os.path.join(out, S.SECOND_FRESH.format(algo="cacla")), [0.2, 0.2])
    lines = S.second_block_lines(out, os.path.join(out, "tune"))
    assert "| 1 | 0.450 +- 0.166 | 0.60 0.60 | 0.0000 |" in lines  # std of .2 .4 .6 .6
    assert "| 2 | 0.300 +- 0.200 | 0.10 0.10 | 0.0000 |" in lines
    assert "Pick over the 10 tuning seeds: **1**." in lines
    first, second, both = (x for x in lines if x.startswith("- Fresh seeds"))
    assert "CACLA+CMC 0.400 +- 0.100 vs CACLA 0.200 +- 0.100; difference +0.200" in first
    assert "CACLA+CMC 0.400 +- 0.000 vs CACLA 0.200 +- 0.000; difference +0.200" in second
    # Pooled, 4 seeds a side: 2 of the 70 splits are as extreme (the two 0.3s swap places).
    assert both.endswith(f"p = {S.format_p(2 / 70)}.") and "difference +0.200" in both
    # Fresh seeds alone (no second tuning block): the first block's pick, 2, stands.
    shutil.rmtree(os.path.join(out, S.SECOND_TUNE))
    os.rename(os.path.join(out, "fresh_cacla+cmc"), os.path.join(out, "kept"))
    _run(os.path.join(out, "fresh", "cacla+cmc", "plan_lr=2"), [0.3, 0.5])  # stage 3's layout
    _run(os.path.join(out, "fresh", "cacla", "plan_lr=2"), [0.1, 0.3])
    os.remove(os.path.join(out, "fresh_cacla", "metrics.csv"))
    lines = S.second_block_lines(out, os.path.join(out, "tune"))
    assert not any(x.startswith("| ") for x in lines) and "Pick over" not in "".join(lines)
    assert len([x for x in lines if x.startswith("- Fresh seeds")]) == 3


def test_a_study_on_warp_runs_grasp_there_and_its_report_says_so(tmp_path):
    cfg = S.base_config("paper", "grasp", 10, impl="warp")
    assert (cfg.env.task, cfg.env.impl, cfg.env.reward, cfg.env.obs) == (
        "grasp",
        "warp",
        "sparse",
        "state",
    )
    assert S.base_config("paper", "grasp", 10).env.impl == "jax"
    with pytest.raises(SystemExit, match="grasp's"):
        S.main(["--preset", "paper", "--task", "reach", "--impl", "warp", "--no-run"])
    # The report's header names the physics from the tuning runs' config.json.
    root, results = tmp_path / "root", tmp_path / "results"
    tune = os.path.join(S.study_dir(str(root), "paper", "grasp"), "tune")
    _sweep(tune, {1.0: [0.2, 0.4], 2.0: [0.5, 0.5]})
    for c in (S.base_config("paper", "grasp", 10), cfg):
        with open(os.path.join(tune, "config.json"), "w") as f:
            json.dump(runner.config_to_dict(c), f)
        if c.env.impl == "jax":
            assert "Warp" not in S.report(str(root), "paper", "grasp", str(results))
    assert "state observations, physics on MuJoCo Warp" in S.report(
        str(root), "paper", "grasp", str(results)
    )


def test_the_untrained_model_ablation_is_reported_against_the_picks_fresh_runs(tmp_path):
    out = str(tmp_path)
    _run(os.path.join(out, "fresh_cacla+cmc"), [0.5, 0.7])
    _run(os.path.join(out, "fresh_cacla"), [0.3, 0.4])
    assert S.untrained_model_lines(out, 2.0) == []  # no ablation runs yet
    d = os.path.join(out, S.UNTRAINED)
    _run(d, [0.1, 0.2])
    cfg = C.replace(
        S.base_config("paper", "reach", 10),
        cmc={"lr_model": 0.0, "plan_lr": 2.0},
        train={"seed": S.FRESH_SEED},
    )
    with open(os.path.join(d, "config.json"), "w") as f:
        json.dump(runner.config_to_dict(cfg), f)
    lines = S.untrained_model_lines(out, 2.0)
    assert "CACLA+CMC 0.150 +- 0.050 (0.10 0.20)" in lines[1]
    below, above = lines[2:]
    # 2 seeds a side: 1 of the 6 splits is as extreme as each (complete separation).
    assert below.startswith("- untrained model > CACLA: -0.200") and below.endswith("p = 1.000.")
    assert above.startswith("- learned model > untrained: +0.450")
    assert above.endswith(f"p = {S.format_p(1 / 6)}.")
    # A run that is not the pick's ablation is named, not compared.
    assert "not the pick's ablation" in S.untrained_model_lines(out, 3.0)[1]


def test_the_baseline_on_the_tuning_seeds_is_each_seeds_mean_and_range_over_its_copies():
    copies = np.array([[0.2, 0.0], [0.6, 0.0], [0.4, 0.1]])  # 3 copies x 2 seeds
    rows = [(1.0, {"success": np.array([0.5, 0.3])}), (10.0, {"success": np.array([0.0, 0.0])})]
    (line,) = S.baseline_lines(copies, rows)[1:]
    assert "3 copies" in line and "success 0.217;" in line
    assert "0.40 (0.20-0.60) 0.03 (0.00-0.10)" in line
    # CMC minus the per-seed means (0.4, 0.0333): (0.1 + 0.2667) / 2 and -(0.4333) / 2.
    assert line.endswith("1: +0.183, 10: -0.217.")


def test_the_initial_actions_and_rollouts_are_those_of_the_keys_training_starts_from():
    # The authors' schedule learns after an episode: its first episode acts untrained, from the
    # same keys and noise as the rollouts.
    cfg = C.replace(
        C.tiny(S.base_config("authors", "reach", 2)), env={"reward": "dense"}, train={"seeds": 2}
    )
    cfg = C.with_algo(cfg, "cacla")
    program = train.make_program(cfg)
    acts = init_actions.initial_actions(cfg, 100, 2)
    assert acts.shape == (2, init_actions.RESETS, program.env.action_size)
    reset, _ = train.env_fns(program.env)
    obs = jax.vmap(reset)(jax.random.split(jax.random.PRNGKey(7), init_actions.RESETS)).obs
    for i, key in enumerate(runs.seed_keys(100, 2)):
        params = program.init(key).agent.params
        want = program.agent.act(params, program.agent.encode(params, obs["state"]))
        np.testing.assert_allclose(acts[i], want, rtol=1e-6, atol=1e-7)
    assert not np.allclose(acts[0], acts[1])  # two seeds, two actors
    (rolled,) = init_actions.untrained_rows(cfg, 100, 2, 1, cfg.agent.noise_std)
    _, trained = runs.episode_fn(program, 1, "vmap")(runs.init_seeds(program, 100, 2))
    for k in ("return_ext", "env_steps", "success"):
        np.testing.assert_array_equal(rolled[k], np.asarray(trained[k]), err_msg=k)
    assert rolled["return_ext"][0] != rolled["return_ext"][1]


def test_a_study_at_another_noise_is_a_study_of_its_own_and_its_report_says_so(
    tmp_path, monkeypatch
):
    calls = []
    monkeypatch.setattr(S.runner, "run", lambda cfg, out, **kw: calls.append((cfg, out)))
    root = str(tmp_path / "root")
    argv = ["--preset", "paper", "--task", "grasp", "--root", root, "--results", str(tmp_path)]
    S.main([*argv, "--noise-std", "20", "--one-program"])
    ((cfg, out),) = calls
    assert out == os.path.join(S.study_dir(root, "paper", "grasp", "_noise20"), S.ONE)
    assert cfg.agent.noise_std == 20.0 and S.base_config("paper", "grasp", 9).agent.noise_std == 1
    with pytest.raises(SystemExit, match="drop --suffix"):
        S.main([*argv, "--noise-std", "20", "--suffix", "_x", "--no-run"])
    # The report's header names a noise that is not the preset's.
    tune = os.path.join(S.study_dir(root, "paper", "grasp", "_noise20"), "tune")
    _sweep(tune, {1.0: [0.2, 0.4]})
    with open(os.path.join(tune, "config.json"), "w") as f:
        json.dump(runner.config_to_dict(cfg), f)
    md = S.report(root, "paper", "grasp", str(tmp_path), "_noise20")
    assert "exploration noise std 20 degrees (the preset's 1)" in md.splitlines()[0]
    assert os.path.exists(tmp_path / "sensitivity_paper_grasp_noise20.md")
