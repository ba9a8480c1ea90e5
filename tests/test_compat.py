"""The Brax shim: installed only where JAX lacks the call, once, and laid out the way pmap and
Brax read it. Brax's trainers running with it are in test_ecosystem.py."""

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import jax
import pytest

from cmc_jax import compat

NAME = "device_put_replicated"
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def jax_without_shims():
    """The jax module as JAX ships it: an earlier test may have installed the shims."""
    saved = {n: vars(jax).pop(n) for n in compat.SHIMS if n in vars(jax)}
    if any(hasattr(jax, n) for n in compat.SHIMS):
        vars(jax).update(saved)
        pytest.skip(f"this JAX still has jax.{NAME}: nothing to shim")
    yield
    for n in compat.SHIMS:
        vars(jax).pop(n, None)
    vars(jax).update(saved)


def test_install_sets_the_missing_call_once(jax_without_shims):
    assert compat.install_brax_shims() is True
    assert jax.device_put_replicated is compat.device_put_replicated
    assert compat.install_brax_shims() is False
    assert jax.device_put_replicated is compat.device_put_replicated


def test_install_leaves_a_call_jax_has_alone(jax_without_shims, monkeypatch):
    def own(x, devices):
        return x

    monkeypatch.setattr(jax, NAME, own, raising=False)
    assert compat.install_brax_shims() is False
    assert jax.device_put_replicated is own


@pytest.mark.parametrize("devices", [[], (), None])
def test_no_devices_is_refused(devices):
    with pytest.raises(ValueError, match="non-empty sequence of devices"):
        compat.device_put_replicated(1.0, devices)


LAYOUT = textwrap.dedent(
    """
    import json
    import jax, jax.numpy as jnp, numpy as np
    from cmc_jax import compat
    devices = jax.local_devices()
    assert len(devices) == 2, devices
    tree = {"w": np.arange(6, dtype=np.float32).reshape(2, 3), "n": 3, "key": jax.random.key(0)}
    out = compat.device_put_replicated(tree, devices)
    report = {
        k: {
            "shape": list(v.shape),
            "type": str(jax.typeof(v)),
            "shards": [[s.device.id, list(s.data.shape)] for s in v.addressable_shards],
        }
        for k, v in out.items()
    }
    report["w_value"] = np.asarray(out["w"]).tolist()
    report["pmap"] = np.asarray(jax.pmap(lambda t: t["w"].sum() * t["n"])(out)).tolist()
    # Brax's own helper, which calls jax.device_put_replicated, once the shim is in.
    assert compat.install_brax_shims()
    from brax.training import pmap
    report["brax"] = list(pmap.bcast_local_devices(jnp.ones(4), 2).shape)
    print("REPORT" + json.dumps(report))
    """
)


def test_replicas_lie_one_per_device_and_pmap_takes_them():
    pytest.importorskip("brax")
    flags = f"--xla_force_host_platform_device_count=2 {os.environ.get('XLA_FLAGS', '')}"
    env = {**os.environ, "XLA_FLAGS": flags}
    proc = subprocess.run(
        [sys.executable, "-c", LAYOUT],
        cwd=ROOT,  # the checkout under test, not another install of cmc_jax
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    (line,) = [ln for ln in proc.stdout.splitlines() if ln.startswith("REPORT")]
    r = json.loads(line[len("REPORT") :])
    assert r["w"] == {
        "shape": [2, 2, 3],
        "type": "float32[2,2,3]",
        "shards": [[0, [1, 2, 3]], [1, [1, 2, 3]]],
    }
    # A Python int stays weakly typed, as jax.device_put_replicated left it; a key stays a key.
    assert r["n"] == {"shape": [2], "type": "~int32[2]", "shards": [[0, [1]], [1, [1]]]}
    assert r["key"]["type"] == "key<fry>[2]" and r["key"]["shards"] == [[0, [1]], [1, [1]]]
    w = [[0.0, 1.0, 2.0], [3.0, 4.0, 5.0]]
    assert r["w_value"] == [w, w]
    assert r["pmap"] == [45.0, 45.0]  # (0 + 1 + ... + 5) * 3 on each device
    assert r["brax"] == [2, 4]
