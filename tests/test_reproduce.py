"""experiments/reproduce.py: the budgets' configs, the runs each figure needs, and the table and
figures it writes from runs' metrics.csv (synthetic runs with hand-computed answers; the runs
themselves are the training program's, tested in test_train.py)."""

import argparse
import csv
import gzip
import json
import os

import numpy as np
import pytest

from cmc_jax import config as C
from cmc_jax import plotting, runner
from experiments import reproduce


def _fake_run(d, algo, episodes, seeds=2, warmup=3, device="Fake GPU", success=None):
    """return_ext = episode x (seed + 1); success = success[seed] (default: the seed's parity);
    no update (critic_loss 0) in episodes 1..warmup, and in seed 0 of the episode after (so that
    one is not a warm-up episode of the whole run)."""
    success = [s % 2 for s in range(seeds)] if success is None else success
    os.makedirs(d)
    with open(os.path.join(d, "metrics.csv"), "w", newline="") as f:
        w = csv.writer(f)
        cols = ["episode", "seed", "return_ext", "success", "critic_loss", "model_error", "wall_s"]
        w.writerow(cols)
        for e in range(1, episodes + 1):
            for s in range(seeds):
                idle = e <= warmup or (e == warmup + 1 and s == 0)
                row = [e, s, e * (s + 1), success[s], 0.0 if idle else 0.5, 1.0 / e, 10.0 * e]
                w.writerow(row)
    with open(os.path.join(d, "config.json"), "w") as f:
        json.dump({"agent": {"algo": algo}, "train": {"seeds": seeds}}, f)
    with open(os.path.join(d, "run_info.json"), "w") as f:
        json.dump({"device": device}, f)


def test_final_reward_is_the_seed_mean_of_the_last_tenth_but_at_least_five_episodes(tmp_path):
    short, long = str(tmp_path / "short"), str(tmp_path / "long")
    _fake_run(short, "ddpg", 20)
    _fake_run(long, "ddpg", 100)
    f = reproduce.final_reward(short)
    # 10% of 20 is 2 < 5: episodes 16..20, mean 18 x (seed + 1) = 18, 36 over the two seeds.
    assert f["mean"] == pytest.approx(27.0) and f["std"] == pytest.approx(9.0)
    assert (f["episodes"], f["warmup"], f["wall_s"]) == (20, 3, 200.0)
    g = reproduce.final_reward(long)  # the last 10: episodes 91..100, mean 95.5 and 191
    assert g["mean"] == pytest.approx((95.5 + 191.0) / 2) and g["std"] == pytest.approx(47.75)
    # A finished run is committed gzipped: read the same.
    src = os.path.join(long, "metrics.csv")
    with open(src, "rb") as f, gzip.open(src + ".gz", "wb") as z:
        z.write(f.read())
    os.remove(src)
    assert reproduce._has_run(long) and reproduce.final_reward(long)["mean"] == g["mean"]
    # Compacted to 4 significant digits, the episode and seed kept exactly: the same means.
    os.remove(src + ".gz")
    _fake_run(str(tmp_path / "compact"), "ddpg", 100)
    plotting.compact_metrics(str(tmp_path / "compact"))
    c = reproduce.final_reward(str(tmp_path / "compact"))
    assert c["mean"] == pytest.approx(g["mean"], rel=1e-4) and c["episodes"] == 100
    assert not os.path.exists(str(tmp_path / "compact" / "metrics.csv"))


def test_orderings_test_cmc_against_the_same_actor_rule(tmp_path):
    root = str(tmp_path / "runs")
    sparse = lambda algo: reproduce.run_dir(root, "state", "reach", "sparse", algo)  # noqa: E731
    _fake_run(sparse("cacla+cmc"), "cacla+cmc", 20, success=(1.0, 0.5))
    _fake_run(sparse("cacla"), "cacla", 20, success=(0.0, 0.25))
    _fake_run(sparse("ddpg+cmc"), "ddpg+cmc", 20)  # its baseline is missing: no row
    rows = reproduce.orderings("state", root).splitlines()[2:]
    assert len(rows) == 1
    cells = [c.strip() for c in rows[0].split("|")[1:-1]]
    assert cells[:6] == [
        "reach",
        "sparse",
        "cacla+cmc > cacla",
        "success",
        "1.00 0.50",
        "0.00 0.25",
    ]
    # Means 0.75 vs 0.125; the 6 splits of {1, 0.5, 0, 0.25}: only the observed one is >= 0.625.
    assert cells[6].startswith("0.62 [") and cells[7] == "0.167" and cells[8] == "20 / 20"
    # The dense setting is tested on the episode reward (last 5 episodes: 18 and 36 per seed in
    # both runs): of the 6 splits of {18, 36, 18, 36}, 4 give 0 and one +18, so p = 5/6.
    dense = lambda algo: reproduce.run_dir(root, "state", "reach", "dense", algo)  # noqa: E731
    for algo in ("ddpg+cmc", "ddpg"):
        _fake_run(dense(algo), algo, 20)
    row = reproduce.orderings("state", root).splitlines()[2]
    assert "| reach | dense | ddpg+cmc > ddpg | return_ext | 18.0 36.0 | 18.0 36.0 |" in row
    assert "| 0.833 |" in row
    assert "CMC against the same actor rule" in reproduce.table("state", root)
    # Sparse grasp is tested on the episode reward, the paper's metric (a topple gives -1 there,
    # so it is not the success rate): last 5 of 20 episodes, 18 and 36 per seed in both runs.
    grasp = lambda algo: reproduce.run_dir(root, "state", "grasp", "sparse", algo)  # noqa: E731
    for algo in ("cacla+cmc", "cacla"):
        _fake_run(grasp(algo), algo, 20, success=(1.0, 1.0))
    row = [r for r in reproduce.orderings("state", root).splitlines() if "| grasp |" in r][0]
    assert "| grasp | sparse | cacla+cmc > cacla | return_ext | 18.00 36.00 | 18.00 36.00 |" in row


def test_diagnostics_first_and_last_tenth_of_the_cmc_runs(tmp_path):
    root = str(tmp_path / "runs")
    _fake_run(reproduce.run_dir(root, "state", "reach", "sparse", "cacla+cmc"), "cacla+cmc", 50)
    _fake_run(reproduce.run_dir(root, "state", "reach", "sparse", "cacla"), "cacla", 50)
    rows = reproduce.diagnostics("state", root).splitlines()[2:]
    assert len(rows) == 1 and rows[0].startswith("| reach | sparse | cacla+cmc |")
    cells = [c.strip() for c in rows[0].split("|")[1:-1]]
    # model_error = 1 / episode: episodes 1..5 average 0.457, episodes 46..50 0.0209; the fake
    # run logs no planner metrics.
    i = 3 + reproduce.DIAGNOSTICS.index("model_error")
    assert cells[i] == "0.457 -> 0.0209" and cells[3] == "-" and cells[-1] == "50"


def test_table_lists_the_existing_runs_in_claim_order_and_write_table_keeps_the_prose(tmp_path):
    root = str(tmp_path / "runs")
    for algo in ("cacla+cmc", "ddpg"):
        _fake_run(reproduce.run_dir(root, "short", "reach", "sparse", algo), algo, 20)
    text = reproduce.table("short", root)
    rows = text.split("\n\n")[0].splitlines()[2:]  # the claims; the diagnostics follow
    assert len(rows) == 2
    assert rows[0].startswith("| 5 | reach | sparse | ddpg | no improvement | 27.00 ± 9.00 (2")
    assert rows[1].startswith("| 5 | reach | sparse | cacla+cmc | 0.94 | 27.00 ± 9.00")
    assert rows[0].endswith("| 0.00 1.00 | 20 (3) | 200 | Fake GPU |")

    md = str(tmp_path / "REPRODUCTION.md")
    with open(md, "w") as f:
        f.write("# Title\n\nfindings above\n")
    reproduce.write_table(md, "short", "first")
    with open(md, "a") as f:
        f.write("\nfindings below\n")
    reproduce.write_table(md, "short", "second")
    reproduce.write_table(md, "full", "other budget")
    with open(md) as f:
        doc = f.read()
    assert "first" not in doc and doc.count("second") == 1 and "other budget" in doc
    assert doc.index("findings above") < doc.index("second") < doc.index("findings below")


def test_no_run_writes_the_figure_and_table_from_existing_runs(tmp_path):
    root, res = str(tmp_path / "runs"), str(tmp_path / "results")
    for algo in C.ALGOS:
        _fake_run(reproduce.run_dir(root, "short", "reach", "dense", algo), algo, 12)
    reproduce.main(
        ["--figure", "5", "--budget", "short", "--no-run", "--root", root, "--results", res]
    )
    with open(os.path.join(res, "fig5.png"), "rb") as f:
        assert f.read(8) == b"\x89PNG\r\n\x1a\n"
    with open(os.path.join(res, "REPRODUCTION.md")) as f:
        doc = f.read()
    assert doc.count("| 5 | reach | dense |") == 4 and "| 5 | reach | sparse |" not in doc
    # Another budget's figure gets its own name and leaves the short one's alone.
    for algo in C.ALGOS:
        _fake_run(reproduce.run_dir(root, "state", "reach", "dense", algo), algo, 12)
    before = os.path.getmtime(os.path.join(res, "fig5.png"))
    reproduce.main(
        ["--figure", "5", "--budget", "state", "--no-run", "--root", root, "--results", res]
    )
    assert os.path.exists(os.path.join(res, "fig5_state.png"))
    assert os.path.getmtime(os.path.join(res, "fig5.png")) == before


def test_budgets_configs_and_the_runs_each_figure_needs(tmp_path):
    short = reproduce._config("short", "grasp", "sparse", "cacla+cmc")
    fast = C.preset("fast")
    assert short.agent.warmup_steps == fast.agent.batch_size < fast.agent.warmup_steps
    assert (short.train.seeds, short.train.episodes_per_chunk) == (5, 5)
    assert (short.env.task, short.env.reward, C.algo_name(short)) == (
        "grasp",
        "sparse",
        "cacla+cmc",
    )
    full = reproduce._config("full", "reach", "dense", "ddpg", horizon=5)
    paper = C.preset("paper")
    assert full.agent.warmup_steps == paper.agent.warmup_steps
    assert (full.train.episodes, full.cmc.horizon, full.agent.batch_size) == (10_000, 5, 256)

    root = str(tmp_path)
    assert len(reproduce.jobs("5", "smoke", root)) == 8  # 2 reward settings x 4 algos
    nine = reproduce.jobs("9", "smoke", root)
    assert {C.algo_name(c) for c, _ in nine} == {"ddpg+cmc", "cacla+cmc"} and len(nine) == 4
    ten = reproduce.jobs("10", "smoke", root)
    assert [c.cmc.horizon for c, _ in ten] == list(reproduce.HORIZONS)
    assert len({out for _, out in ten}) == 5  # one directory per horizon
    assert np.all([c.env.task == "grasp" for c, _ in ten])


def test_only_algos_and_episodes_select_the_figures_runs(tmp_path):
    def args(**kw):
        base = {"figure": "8", "budget": "state", "root": str(tmp_path), "only": None}
        return argparse.Namespace(
            **{**base, "algos": None, "episodes": None, "horizons": None, **kw}
        )

    assert len(reproduce.selected_jobs(args())) == 8
    todo = reproduce.selected_jobs(args(only="grasp_dense", algos="cacla,cacla+cmc", episodes=7))
    assert [(C.algo_name(c), c.env.reward, c.train.episodes) for c, _ in todo] == [
        ("cacla", "dense", 7),
        ("cacla+cmc", "dense", 7),
    ]
    # The pair still goes to the run directories the figure and the table read.
    assert [out for _, out in todo] == [
        reproduce.run_dir(str(tmp_path), "state", "grasp", "dense", a)
        for a in ("cacla", "cacla+cmc")
    ]
    with pytest.raises(SystemExit, match="unknown algo 'sac'"):
        reproduce.selected_jobs(args(algos="cacla,sac"))
    # Figure 10 without H = 3, which is figure 8's CACLA+CMC run.
    ten = reproduce.selected_jobs(args(figure="10", horizons="1,2,4,5"))
    assert [c.cmc.horizon for c, _ in ten] == [1, 2, 4, 5]
    for bad, why in (("3,7", "horizons are"), ("1,x", "integers")):
        with pytest.raises(SystemExit, match=why):
            reproduce.selected_jobs(args(figure="10", horizons=bad))
    with pytest.raises(SystemExit, match="only figure 10"):
        reproduce.selected_jobs(args(horizons="1"))


def test_horizons_compare_at_the_length_all_of_them_have(tmp_path):
    root = str(tmp_path)
    d = lambda h: reproduce.run_dir(root, "state", "grasp", "sparse", "cacla+cmc", h)  # noqa: E731
    assert reproduce.horizons("state", root) == ""  # no runs
    _fake_run(d(3), "cacla+cmc", 200, seeds=3)  # figure 8's run, longer
    assert reproduce.horizons("state", root) == ""  # one horizon compares with nothing
    _fake_run(d(1), "cacla+cmc", 100, seeds=3)
    runs = reproduce.horizon_runs("state", root)
    assert sorted(runs) == [1, 3] and all(len(r["episodes"]) == 100 for r in runs.values())
    # Both cut to episodes 1..100: the last 10 are 91..100, reward 95.5 x (seed + 1) in each, so
    # the two horizons are equal. Of the 20 splits of the 6 seeds, 8 tie (one seed of each value
    # on each side) and half of the other 12 favour H = 3: p = (8 + 6) / 20.
    rows = reproduce.horizons("state", root).splitlines()[2:]
    assert [r.split(" | ")[0] for r in rows] == ["| 1", "| 3"]
    assert "191.00 ± 77.98" in rows[0] and "+0.00 [" in rows[0] and "| 0.700 | 100 |" in rows[0]
    assert rows[1].endswith("| - | - | 100 |")  # H = 3 against itself: nothing
    assert "Figure 10, the planning horizon" in reproduce.table("state", root)


def _state_configs(monkeypatch):
    real = reproduce._config

    def state_config(*args, **kw):
        return C.replace(real(*args, **kw), env={"obs": "state"})

    monkeypatch.setattr(reproduce, "_config", state_config)


@pytest.mark.xdist_group("reproduce_runs")  # one worker: the second test reuses the compile
def test_a_settings_four_algos_run_as_one_program_into_the_run_dirs(tmp_path, monkeypatch):
    """reproduce runs each setting's algos as one sweep whose points are the run directories the
    table and figures read (smoke budget, state observations to stay cheap)."""
    root, res = str(tmp_path / "runs"), str(tmp_path / "results")
    _state_configs(monkeypatch)
    argv = ["--figure", "5", "--budget", "smoke", "--only", "reach_dense"]
    reproduce.main([*argv, "--episodes", "2", "--root", root, "--results", res])
    setting = os.path.dirname(reproduce.run_dir(root, "smoke", "reach", "dense", "ddpg"))
    with open(os.path.join(setting, "sweep.json")) as f:
        assert json.load(f)["sweep"] == {"agent.algo": list(C.ALGOS)}
    for algo in C.ALGOS:
        d = reproduce.run_dir(root, "smoke", "reach", "dense", algo)
        with open(os.path.join(d, "config.json")) as f:
            assert C.algo_name(runner.config_from_dict(json.load(f))) == algo
        assert reproduce.final_reward(d)["episodes"] == 2
    with open(os.path.join(res, "REPRODUCTION.md")) as f:
        doc = f.read()
    assert doc.count("| 5 | reach | dense |") == 4
    # The orderings: CMC against no CMC for each actor rule, an exact p over 2 + 2 seeds (k / 6).
    for cmc, base in reproduce.ORDERINGS:
        row = next(line for line in doc.splitlines() if f"| {cmc} > {base} | return_ext |" in line)
        p = float(row.split("|")[8])
        assert p in {round(k / 6, 3) for k in range(1, 7)}, row


@pytest.mark.xdist_group("reproduce_runs")
def test_together_runs_a_tasks_settings_as_one_program_that_the_readers_find(tmp_path, monkeypatch):
    """--together: both rewards' runs as one sweep over env.reward and agent.algo in the task's
    directory; the table reads them there, and a setting's own program, where it has one, first."""
    root, res = str(tmp_path / "runs"), str(tmp_path / "results")
    _state_configs(monkeypatch)
    argv = ["--figure", "5", "--budget", "smoke", "--algos", "ddpg,cacla+cmc", "--episodes", "2"]
    reproduce.main([*argv, "--together", "--root", root, "--results", res])
    with open(os.path.join(root, "smoke", "reach", "sweep.json")) as f:
        sweep = json.load(f)
    grid = {"env.reward": ["dense", "sparse"], "agent.algo": ["ddpg", "cacla+cmc"]}
    assert sweep["sweep"] == grid
    assert len(sweep["variants"]) == 4
    for reward in ("dense", "sparse"):
        for algo in ("ddpg", "cacla+cmc"):
            d = reproduce.run_dir(root, "smoke", "reach", reward, algo)
            assert d == os.path.join(root, "smoke", "reach", reward, algo)
            with open(os.path.join(d, "config.json")) as f:
                cfg = runner.config_from_dict(json.load(f))
            assert (cfg.env.reward, C.algo_name(cfg)) == (reward, algo)
            assert reproduce.final_reward(d)["episodes"] == 2
    with open(os.path.join(res, "REPRODUCTION.md")) as f:
        doc = f.read()
    assert doc.count("| 5 | reach | dense |") == doc.count("| 5 | reach | sparse |") == 2
    apart = reproduce.run_dir(root, "smoke", "reach", "dense", "ddpg", together=False)
    _fake_run(apart, "ddpg", 3)
    assert reproduce.run_dir(root, "smoke", "reach", "dense", "ddpg") == apart
    for bad in (["--figure", "10"], ["--figure", "5", "--parallel"]):
        with pytest.raises(SystemExit, match="--together"):
            reproduce.main([*bad, "--together", "--root", root, "--results", res])
