"""Seeds split over devices: a 4-seed run on 2 (forced CPU) devices gives the rows of 1 device."""

import os
import subprocess
import sys
import textwrap

SCRIPT = textwrap.dedent(
    """
    import csv, json, sys
    import jax
    from cmc_jax import config as C, runner
    assert jax.local_device_count() == 2, jax.devices()
    cfg = C.replace(C.ci(), train={"episodes": 1, "seeds": 4})  # episode 1 learns from step 8
    out = sys.argv[1]
    rows = {}
    for n in (1, 2):
        d = f"{out}/d{n}"
        runner.run(cfg, d, progress=False, plot=False, devices=n)
        with open(f"{d}/metrics.csv") as f:
            rows[n] = list(csv.DictReader(f))
    try:
        runner.num_devices(4, 3)
    except runner.RunError as e:
        rows["error"] = str(e)
    print("ROWS" + json.dumps(rows))
    """
)


def test_four_seeds_on_two_devices_match_one_device(tmp_path):
    flags = f"--xla_force_host_platform_device_count=2 {os.environ.get('XLA_FLAGS', '')}"
    env = {**os.environ, "XLA_FLAGS": flags}
    proc = subprocess.run(
        [sys.executable, "-c", SCRIPT, str(tmp_path)],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    import json

    rows = json.loads(proc.stdout.split("ROWS", 1)[1])
    one, two = rows["1"], rows["2"]
    assert len(one) == len(two) == 4
    assert "local device" in rows["error"]
    exact = ("episode", "seed", "env_steps", "success", "planner_fraction", "return_ext")
    for a, b in zip(one, two, strict=True):
        for k in exact:
            assert a[k] == b[k], (k, a, b)
        # XLA's CPU kernels at batch 4 and batch 2 round differently in the last bits.
        for k in ("critic_loss", "actor_loss", "rec_loss", "model_loss", "model_error", "lp"):
            x, y = float(a[k]), float(b[k])
            assert abs(x - y) <= 1e-4 * max(1.0, abs(x)), (k, x, y)
