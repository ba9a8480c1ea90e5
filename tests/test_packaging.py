"""The package ships what it reads at run time: a wheel (non-editable install) carries only the
files inside cmc_jax/ that pyproject.toml's package-data names, so each env's MJCF must be one."""

import fnmatch
import tomllib
from pathlib import Path

import cmc_jax
from cmc_jax.envs import grasp, reach

ROOT = Path(__file__).resolve().parents[1]


def test_every_env_model_is_package_data():
    package = Path(cmc_jax.__file__).resolve().parent
    with open(ROOT / "pyproject.toml", "rb") as f:
        globs = tomllib.load(f)["tool"]["setuptools"]["package-data"]["cmc_jax"]
    for path in (reach.XML_PATH, grasp.XML_PATH):
        assert path.is_file(), path
        rel = path.resolve().relative_to(package).as_posix()  # raises if outside the package
        assert any(fnmatch.fnmatch(rel, g) for g in globs), (rel, globs)
