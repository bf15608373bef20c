"""Estimator plugins: an installed package's entry point and ``--plugin MODULE`` reach every command.

A tiny plugin package is built (a wheel, written as PEP 427 says) and pip-installed
(``pip install --target``, no network) into a temporary directory put on ``PYTHONPATH``; its estimator wraps the built-in legacy estimator, so
the independent answer is the legacy estimator's own numbers. ``replay``, ``bench`` and
``balance`` run it in separate processes, the Monte Carlo trials on spawned process pools.
"""

from __future__ import annotations

import base64
import hashlib
import json
import os
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import pytest

from ranger_est.errors import PluginError
from ranger_est.fusion import registry

ROOT = Path(__file__).resolve().parents[1]

#: An estimator that is the legacy estimator behind another class (the fused loop engine, since
#: the compiled loop only knows the built-in classes); the plugin registers it as ``name``.
MIRROR = '''
from ranger_est.fusion import Estimator, register
from ranger_est.fusion.legacy import LegacyEstimator


class Mirror(Estimator):
    """The legacy estimator, wrapped: the same numbers from a class the library does not know."""

    def __init__(self, context):
        self.inner = LegacyEstimator.from_context(context)

    def reset(self):
        self.inner.reset()

    def step(self, frame):
        return self.inner.step(frame)


register({name!r}, Mirror, "the legacy estimator, wrapped (plugin test)")
'''

def _wheel(tmp: Path, dist: str, module: str, source: str) -> Path:
    """A wheel (PEP 427) of one module whose entry point of ``ranger_est.estimators`` is the module."""
    name = dist.replace("-", "_")
    info = f"{name}-0.1.dist-info"
    files = {
        f"{module}/__init__.py": textwrap.dedent(source),
        f"{info}/METADATA": f"Metadata-Version: 2.1\nName: {dist}\nVersion: 0.1\n",
        f"{info}/WHEEL": "Wheel-Version: 1.0\nGenerator: tests/test_plugins.py\nRoot-Is-Purelib: true\n"
                         "Tag: py3-none-any\n",
        f"{info}/entry_points.txt": f"[{registry.ENTRY_POINT_GROUP}]\n{dist} = {module}\n",
    }
    record = [f"{path},sha256={_digest(text)},{len(text.encode())}" for path, text in files.items()]
    files[f"{info}/RECORD"] = "\n".join([*record, f"{info}/RECORD,,"]) + "\n"
    path = tmp / f"{name}-0.1-py3-none-any.whl"
    with zipfile.ZipFile(path, "w") as whl:
        for member, text in files.items():
            whl.writestr(member, text)
    return path


def _digest(text: str) -> str:
    return base64.urlsafe_b64encode(hashlib.sha256(text.encode()).digest()).rstrip(b"=").decode()


def _install(tmp: Path, dist: str, module: str, source: str) -> Path:
    """Build the plugin's wheel and pip-install it into a directory of its own (no network)."""
    site = tmp / f"site-{dist}"
    subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-index",
                    "--target", str(site), str(_wheel(tmp, dist, module, source))],
                   check=True, capture_output=True, text=True)
    assert (site / module / "__init__.py").exists()
    return site


@pytest.fixture(scope="module")
def plugin_env(tmp_path_factory):
    """Environment of the commands: the installed plugin, a loose --plugin module, this tree."""
    tmp = tmp_path_factory.mktemp("plugins")
    site = _install(tmp, "ranger-mirror-plugin", "ranger_mirror_plugin", MIRROR.format(name="mirror"))
    loose = tmp / "loose"
    loose.mkdir()
    (loose / "loose_mirror.py").write_text(textwrap.dedent(MIRROR.format(name="loose-mirror")))
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(site), str(loose), str(ROOT),
                                         *filter(None, [env.get("PYTHONPATH")])])
    env["MPLBACKEND"] = "Agg"
    return {"env": env, "tmp": tmp}


def _cli(plugin_env, *args: str, ok: bool = True) -> subprocess.CompletedProcess:
    proc = subprocess.run([sys.executable, "-m", "ranger_est.cli.main", *args], env=plugin_env["env"],
                          cwd=plugin_env["tmp"], capture_output=True, text=True, timeout=900)
    if ok:
        assert proc.returncode == 0, proc.stderr[-3000:]
    return proc


@pytest.fixture(scope="module")
def balance_log(plugin_env):
    path = plugin_env["tmp"] / "balance.mcap"
    _cli(plugin_env, "dataset", "generate", "balance", "--seed", "3", "--seconds", "12", "--out", str(path))
    return path


def test_entry_point_estimator_replays_like_the_estimator_it_wraps(plugin_env, balance_log):
    out = plugin_env["tmp"] / "replayed.mcap"
    proc = _cli(plugin_env, "replay", str(balance_log), "--estimators", "mirror,legacy", "--out", str(out),
                "--json")
    scores = json.loads(proc.stdout)["estimators"]
    assert scores["mirror"] == scores["legacy"]
    assert scores["mirror"]["abs_theta_at_10s_rad"] is not None
    listed = _cli(plugin_env, "replay", "--help").stdout
    assert "mirror" in listed  # the installed plugin appears in every command's list


def test_entry_point_estimator_in_bench_with_a_process_pool(plugin_env):
    proc = _cli(plugin_env, "bench", "--quick", "--datasets", "rest", "--trials", "1", "--estimators",
                "mirror,legacy", "--workers", "2", "--out", str(plugin_env["tmp"] / "bench"), "--json")
    doc = json.loads(proc.stdout)
    rest = doc["datasets"]["rest"]["estimators"]
    assert rest["mirror"]["status"] == "ok" and rest["mirror"]["drift"] == rest["legacy"]["drift"]
    rows = {r["estimator"]: r for r in doc["closed_loop"]["results"]}
    assert rows["mirror"]["status"] == "ok", rows["mirror"]
    assert {**rows["mirror"], "estimator": "legacy"} == rows["legacy"]


BALANCE_TRIALS = ["--trials", "2", "--seconds", "1.0", "--workers", "2", "--json"]


@pytest.fixture(scope="module")
def legacy_balance(plugin_env):
    return json.loads(_cli(plugin_env, "balance", "--estimator", "legacy", *BALANCE_TRIALS).stdout)


@pytest.mark.parametrize("plugin_args", [[], ["--plugin", "loose_mirror"]], ids=["entry-point", "--plugin"])
def test_plugin_estimator_in_balance_with_a_process_pool(plugin_env, plugin_args, legacy_balance):
    name = "loose-mirror" if plugin_args else "mirror"
    plugin = json.loads(_cli(plugin_env, *plugin_args, "balance", "--estimator", name, *BALANCE_TRIALS).stdout)
    assert plugin["trials"] == 2
    assert {**plugin, "estimator": "legacy"} == legacy_balance


def test_plugin_option_after_the_command_and_bad_plugins_in_one_line(plugin_env, balance_log):
    out = plugin_env["tmp"] / "loose.mcap"
    proc = _cli(plugin_env, "replay", str(balance_log), "--plugin", "loose_mirror", "--estimators",
                "loose-mirror", "--out", str(out), "--json")
    assert json.loads(proc.stdout)["estimators"]["loose-mirror"]["rmse_theta_rad"] > 0.0
    missing = _cli(plugin_env, "--plugin", "no_such_plugin", "replay", "--help", ok=False)
    assert missing.returncode == 2
    assert missing.stderr.strip().splitlines() == [
        "ranger-est: error: cannot load the estimator plugin 'no_such_plugin': "
        "ModuleNotFoundError: No module named 'no_such_plugin'"]
    unknown = _cli(plugin_env, "replay", str(balance_log), "--estimators", "loose-mirror", "--out",
                   str(out), "--force", ok=False)
    assert unknown.returncode == 2 and "unknown estimator(s) loose-mirror" in unknown.stderr


def test_a_broken_installed_plugin_is_one_warning_and_the_rest_works(plugin_env, balance_log):
    site = _install(plugin_env["tmp"], "ranger-broken-plugin", "ranger_broken_plugin",
                    "raise RuntimeError('this plugin is broken')\n")
    env = dict(plugin_env["env"], PYTHONPATH=os.pathsep.join([str(site), plugin_env["env"]["PYTHONPATH"]]))
    proc = subprocess.run([sys.executable, "-m", "ranger_est.cli.main", "replay", str(balance_log),
                           "--estimators", "mirror", "--out", str(plugin_env["tmp"] / "b.mcap"), "--json"],
                          env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["estimators"]["mirror"]["rmse_theta_rad"] > 0.0
    warning = [line for line in proc.stderr.splitlines() if "ranger-broken-plugin" in line]
    assert warning == [
        "ranger-est: warning: the estimator plugin 'ranger-broken-plugin' (ranger_broken_plugin) of "
        "ranger_est.estimators failed to load: RuntimeError: this plugin is broken"]
    proc = subprocess.run([sys.executable, "-m", "ranger_est.cli.main", "replay", str(balance_log),
                           "--estimators", "broken", "--out", str(plugin_env["tmp"] / "c.mcap")],
                          env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 2 and "plugins that failed to load: ranger-broken-plugin" in proc.stderr


def test_an_estimator_registered_interactively_cannot_go_to_a_worker_and_says_why(plugin_env):
    script = textwrap.dedent('''
        from ranger_est.fusion import register
        from ranger_est.fusion.legacy import LegacyEstimator
        from ranger_est.loop import ClosedLoopConfig
        from ranger_est.loop import run_study

        register("notebook", LegacyEstimator.from_context, "registered in __main__")
        run_study(ClosedLoopConfig(balance_s=0.1), [("notebook", "lqr")], 0, 2, workers=2)
    ''')
    proc = subprocess.run([sys.executable, "-c", script], env=plugin_env["env"], capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 1
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith("ranger_est.errors.PluginError: the estimator 'notebook' was registered in "
                           "__main__")
    assert "plugins=[...]" in last and "--plugin MODULE" in last


def test_worker_plugins_name_the_registering_modules():
    namespace = {"__name__": "__main__", "register": registry.register}
    exec("register('interactive-test', lambda context: None, 'test only')", namespace)
    try:
        with pytest.raises(PluginError, match="registered in __main__"):
            registry.worker_plugins(["legacy", "interactive-test"])
        assert registry.worker_plugins(["legacy", "ekf", "truth"]) == ()  # built in: workers have them
        with pytest.raises(ValueError, match="unknown estimator 'nope'"):
            registry.worker_plugins(["nope"])
    finally:
        registry._FACTORIES.pop("interactive-test")
    with pytest.raises(PluginError, match="cannot load the estimator plugin 'no_such_module'"):
        registry.load_plugins(["no_such_module"])
    assert "no_such_module" not in registry.plugins()
