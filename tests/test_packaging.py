"""The package ships what it reads at run time. The MJCF has one source, the top-level
assets/mjcf/; a wheel (what a non-editable install unpacks) must carry it inside cmc_jax/, with
every module of the checkout, and cmc_jax installed from that wheel alone must build both envs."""

import importlib.util
import json
import os
import shutil
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import pytest

import cmc_jax
from cmc_jax.envs import base, grasp, reach

ROOT = Path(__file__).resolve().parents[1]
MJCF = ROOT / "assets" / "mjcf"
# What the build reads from the checkout: pyproject.toml names the rest.
BUILD_INPUTS = ("pyproject.toml", "README.md", "cmc_jax", "experiments", "assets")


def _modules(folder: str) -> set[str]:
    return {
        p.relative_to(ROOT).as_posix()
        for p in (ROOT / folder).rglob("*.py")
        if "__pycache__" not in p.parts
    }


def test_a_checkout_reads_the_one_copy():
    assert Path(cmc_jax.__file__).resolve().parent == ROOT / "cmc_jax", "not this checkout's"
    assert reach.XML_PATH == MJCF / "reach.xml" and grasp.XML_PATH == MJCF / "grasp.xml"
    assert not (ROOT / "cmc_jax" / "assets").exists()  # no second copy inside the package


def test_a_missing_model_names_where_it_looked():
    with pytest.raises(FileNotFoundError, match=r"no MJCF 'nope.xml' in .*assets/mjcf"):
        base.mjcf_path("nope.xml")


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """A wheel built by pip from a copy of the checkout (a build in place leaves build/ behind).
    Offline with the running setuptools where it builds wheels (>= 70.1, what `make setup`
    installs); otherwise pip's isolated build, which fetches setuptools."""
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    src.mkdir()
    for name in BUILD_INPUTS:
        path = ROOT / name
        if path.is_dir():
            shutil.copytree(path, src / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy2(path, src / name)
    offline = importlib.util.find_spec("setuptools.command.bdist_wheel") is not None
    cmd = [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(tmp / "dist")]
    proc = subprocess.run(
        [*cmd, *(["--no-build-isolation"] if offline else []), str(src)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    (whl,) = (tmp / "dist").glob("cmc_jax-*.whl")
    return whl


def test_the_wheel_carries_the_mjcf_and_every_module(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    xml = {f"cmc_jax/assets/mjcf/{p.name}" for p in MJCF.glob("*.xml")}
    assert {"cmc_jax/assets/mjcf/reach.xml", "cmc_jax/assets/mjcf/grasp.xml"} <= xml
    assert xml <= names, xml - names
    # pyproject.toml lists the packages (for the mapping above): a new one must be added there.
    missing = (_modules("cmc_jax") | _modules("experiments")) - names
    assert not missing, f"add their packages to [tool.setuptools] packages: {sorted(missing)}"
    assert not [n for n in names if n.startswith("assets/")]  # no top-level folder in site-packages


LOAD = textwrap.dedent(
    """
    import json, sys
    import cmc_jax
    from cmc_jax import envs
    from cmc_jax.envs import grasp, reach
    out = {"package": cmc_jax.__file__, "xml": [str(reach.XML_PATH), str(grasp.XML_PATH)]}
    out["bodies"] = [envs.make(n, pixels=False).mj_model.nbody for n in ("reach", "grasp")]
    print("LOADED" + json.dumps(out))
    """
)


def test_both_envs_load_from_the_installed_wheel(wheel, tmp_path):
    site = tmp_path / "site"
    proc = subprocess.run(
        [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(site), wheel],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    run_dir = tmp_path / "elsewhere"  # outside the checkout, so only the install can be imported
    run_dir.mkdir()
    proc = subprocess.run(
        [sys.executable, "-c", LOAD],
        cwd=run_dir,
        env={**os.environ, "PYTHONPATH": str(site)},
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    (line,) = [ln for ln in proc.stdout.splitlines() if ln.startswith("LOADED")]
    out = json.loads(line[len("LOADED") :])
    installed = (site / "cmc_jax").resolve()
    assert Path(out["package"]).resolve().parent == installed
    assert [Path(p) for p in out["xml"]] == [
        installed / "assets" / "mjcf" / "reach.xml",
        installed / "assets" / "mjcf" / "grasp.xml",
    ]
    assert all(n > 1 for n in out["bodies"])
