"""Seeds split over devices: a run on 2 (forced CPU) devices gives the rows of the same run on 1."""

import json
import os
import subprocess
import sys
import textwrap

import jax
import pytest

from cmc_jax import config as C
from cmc_jax import plotting, runner

# test_train's CACLA+CMC pixel run (episode 1 learns from step 8 on): in this xdist group its
# one-device program is compiled once for the four tests that run it, so only the child's
# two-device program is new here (a second compile in the child was ~25 s of the suite).
CFG = C.with_algo(C.replace(C.ci(), env={"obs": "pixels"}, train={"episodes": 1}), "cacla+cmc")

SCRIPT = textwrap.dedent(
    """
    import json, sys
    import jax
    from cmc_jax import runner
    assert jax.local_device_count() == 2, jax.devices()
    cfg = runner.config_from_dict(json.loads(sys.argv[2]))
    # Each device's program steps its share of the runs: one here, which on a GPU learns in
    # XLA's conv form (program_config), as one run alone does.
    seen, real = [], runner.program_config
    runner.program_config = lambda c, runs, platform: seen.append(runs) or real(c, runs, platform)
    runner.run(cfg, sys.argv[1], progress=False, plot=False, devices=2)
    assert seen == [1], seen
    # Warp's frames are drawn on one device: 1 on a two-device machine, and --devices 2 refused.
    assert runner.num_devices(4, None, one_only="renderer 'warp'") == 1
    try:
        runner.num_devices(4, 2, one_only="renderer 'warp'")
    except runner.RunError as e:
        assert "draws on one device" in str(e), e
    else:
        raise AssertionError("--devices 2 with renderer 'warp' ran")
    try:
        runner.num_devices(4, 3)
    except runner.RunError as e:
        print("ERROR" + str(e))
    """
)


@pytest.mark.xdist_group("ci_pixels")
def test_seeds_on_two_devices_match_one_device(tmp_path):
    one_dir, two_dir = str(tmp_path / "d1"), str(tmp_path / "d2")
    flags = f"--xla_force_host_platform_device_count=2 {os.environ.get('XLA_FLAGS', '')}"
    env = {**os.environ, "XLA_FLAGS": flags}
    proc = subprocess.run(
        [sys.executable, "-c", SCRIPT, two_dir, json.dumps(runner.config_to_dict(CFG))],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "local device" in proc.stdout.split("ERROR", 1)[1]
    assert jax.local_device_count() == 1
    runner.run(CFG, one_dir, progress=False, plot=False)
    one, two = plotting.read_rows(one_dir), plotting.read_rows(two_dir)
    # One seed a device: device 1's rows must be seed 1's, computed from seed 1's keys.
    assert len(one) == len(two) == CFG.train.seeds == 2
    exact = ("episode", "seed", "env_steps", "success", "planner_fraction", "return_ext")
    for a, b in zip(one, two, strict=True):
        for k in exact:
            assert a[k] == b[k], (k, a, b)
        # XLA's CPU kernels at batch 2 and batch 1 round differently in the last bits.
        for k in ("critic_loss", "actor_loss", "rec_loss", "model_loss", "model_error", "lp"):
            x, y = float(a[k]), float(b[k])
            assert abs(x - y) <= 1e-4 * max(1.0, abs(x)), (k, x, y)
    assert float(two[1]["critic_loss"]) > 0 and one[0]["critic_loss"] != one[1]["critic_loss"]
