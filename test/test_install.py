"""The package installs for real: the wheel built from the sources holds the whole package
(the numerical core included) and its config, and installed non-editable into a folder of its
own it runs ``copd-twin simulate`` and a short lockstep ``copd-twin launch`` from outside the
repository, with config, presets and scenarios found in the installed share/, never the source
tree. Dependencies (numpy, rclpy, the message package, ...) come from the project's venv."""
import json
import shutil
import subprocess
import zipfile

import pytest

from conftest import REPO_ROOT, VENV_PYTHON
from waiting import scaled

SOURCES = ("setup.py", "setup.cfg", "package.xml", "README.md", "resource", "config",
           "copd_twin")


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """(wheel, target folder) of a non-editable install of a wheel built from a copy of the
    sources (the build leaves nothing in the checkout)."""
    tmp = tmp_path_factory.mktemp("install")
    src = tmp / "src"
    src.mkdir()
    for name in SOURCES:
        path = REPO_ROOT / name
        if path.is_dir():
            shutil.copytree(path, src / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy2(path, src / name)
    pip = [str(VENV_PYTHON), "-m", "pip", "--disable-pip-version-check", "-q"]
    subprocess.run([*pip, "wheel", "--no-deps", "--no-build-isolation", "-w", str(tmp / "dist"),
                    str(src)], cwd=tmp, check=True, capture_output=True, timeout=scaled(300))
    (wheel,) = (tmp / "dist").glob("copd_twin-*.whl")
    target = tmp / "target"
    subprocess.run([*pip, "install", "--no-deps", "--target", str(target), str(wheel)],
                   cwd=tmp, check=True, capture_output=True, timeout=scaled(300))
    return wheel, target


def test_the_wheel_holds_the_core_and_the_config(installed):
    wheel, _ = installed
    names = set(zipfile.ZipFile(wheel).namelist())
    for module in ("model/__init__.py", "model/loop.py", "model/process.py", "model/params.py",
                   "nodes/block_node.py", "streams/msgtypes.py", "cli.py"):
        assert f"copd_twin/{module}" in names, module
    data = "copd_twin-0.1.0.data/data/share/copd_twin/"
    for f in ("package.xml", "config/presets.yaml", "config/process.yaml",
              "config/scenarios/demo.yaml", "config/streams.yaml"):
        assert data + f in names, f


def installed_env(ros_env, target):
    return {**ros_env, "PYTHONPATH": str(target)}


def test_installed_package_simulates_from_outside_the_repository(installed, ros_env, tmp_path):
    _, target = installed
    env = installed_env(ros_env, target)
    where = subprocess.run(
        [str(VENV_PYTHON), "-c", "import copd_twin, copd_twin.model.config as c; "
                                 "print(copd_twin.__file__); print(c.config_dir())"],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=scaled(60))
    assert where.returncode == 0, where.stderr
    module, config = where.stdout.split()
    assert module.startswith(str(target)) and config == str(target / "share/copd_twin/config")
    res = subprocess.run([str(target / "bin" / "copd-twin"), "simulate", "--preset", "emphysema",
                          "--scenario", "hypoxia", "--duration", "60", "--last", "30", "--json"],
                         cwd=tmp_path, env=env, capture_output=True, text=True,
                         timeout=scaled(300))
    assert res.returncode == 0, res.stderr[-3000:]
    out = json.loads(res.stdout)
    assert 40.0 < out["heart_rate_bpm"] < 120.0, out


def test_installed_package_runs_a_lockstep_launch(installed, ros_env, tmp_path):
    _, target = installed
    res = subprocess.run([str(target / "bin" / "copd-twin"), "launch", "--duration", "5",
                          "--mode", "lockstep", "--no-viz", "--record", str(tmp_path / "r.mcap")],
                         cwd=tmp_path, env=installed_env(ros_env, target), capture_output=True,
                         text=True, timeout=scaled(240), stdin=subprocess.DEVNULL)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-2000:]
    assert "done: 5 s sim" in res.stdout, res.stdout[-3000:]
    assert str(REPO_ROOT) not in res.stdout + res.stderr      # nothing came from the checkout
