"""The public facade: ``import ranger_est`` is cheap, every name of ``__all__`` is the library's own."""

from __future__ import annotations

import importlib
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

import ranger_est

ROOT = Path(__file__).resolve().parents[1]


def test_import_loads_no_subpackage_and_no_numpy():
    code = ("import sys, ranger_est; print(sorted(m for m in sys.modules "
            "if m.startswith('ranger_est') or m in ('numpy', 'numba', 'scipy')))")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])]))
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "['ranger_est']"


@pytest.mark.parametrize("name", sorted(ranger_est._EXPORTS))
def test_every_public_name_is_the_object_of_its_module(name):
    module, attribute = ranger_est._EXPORTS[name]
    expected = importlib.import_module(module)
    if attribute is not None:
        expected = getattr(expected, attribute)
    assert getattr(ranger_est, name) is expected
    assert name in ranger_est.__all__ and name in dir(ranger_est)


def test_the_everyday_names_are_public_and_unknown_ones_fail():
    for name in ("generate_dataset", "read_dataset", "replay", "estimator_context", "run_estimator",
                 "register", "run_trial", "run_study", "run_variants", "metrics", "EstimatorContext"):
        assert name in ranger_est.__all__
    assert ranger_est.available_estimators() == ranger_est.fusion.registry.available()
    with pytest.raises(AttributeError, match="no attribute 'no_such_name'"):
        ranger_est.no_such_name  # noqa: B018


def test_the_package_ships_its_type_annotations():
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert "py.typed" in config["tool"]["setuptools"]["package-data"]["ranger_est"]
    assert (ROOT / "ranger_est" / "py.typed").is_file()
    hints = ranger_est.EstimatorContext.__annotations__
    assert hints["robot"] == "RobotParameters" and hints["sensors"] == "SensorSuiteParameters"
