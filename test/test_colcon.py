"""The README's colcon recipe, as a ROS user runs it: the repository cloned into a workspace,
``colcon build --base-paths src src/copd_twin/interfaces`` (copd_twin, ament_python, and
copd_twin_msgs, ament_cmake), ``source install/setup.bash``, then the twin from the install:
its package, messages and config from install/, never the checkout. The ROS underlay
(``/opt/ros/jazzy`` in the README) is the project's venv here: its prefix holds the same ament
and rosidl packages (PyPI wheels), named by AMENT_PREFIX_PATH / CMAKE_PREFIX_PATH."""
import shutil
import subprocess

import pytest

from conftest import REPO_ROOT, VENV
from test_install import SOURCES
from waiting import scaled


@pytest.fixture(scope="module")
def workspace(tmp_path_factory):
    ws = tmp_path_factory.mktemp("ws")
    src = ws / "src" / "copd_twin"
    for name in (*SOURCES, "msg", "interfaces"):
        path = REPO_ROOT / name
        if path.is_dir():
            shutil.copytree(path, src / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            src.mkdir(parents=True, exist_ok=True)
            shutil.copy2(path, src / name)
    env = {"PATH": f"{VENV / 'bin'}:/usr/bin:/bin", "HOME": str(ws), "LANG": "C.UTF-8",
           "AMENT_PREFIX_PATH": str(VENV), "CMAKE_PREFIX_PATH": str(VENV),
           "MAKEFLAGS": "-j2"}
    res = subprocess.run([str(VENV / "bin" / "colcon"), "build", "--base-paths", "src",
                          "src/copd_twin/interfaces", "--event-handlers", "console_direct-"],
                         cwd=ws, env=env, capture_output=True, text=True,
                         timeout=scaled(900), stdin=subprocess.DEVNULL)
    assert res.returncode == 0, res.stdout[-4000:] + res.stderr[-2000:]
    assert "2 packages finished" in res.stdout, res.stdout[-2000:]
    return ws


def sourced(ws, ros_env, command):
    """``command`` run by bash after ``source install/setup.bash``, from outside both trees."""
    script = f"source {ws}/install/setup.bash && cd {ws} && {command}"
    return subprocess.run(["bash", "-c", script], env=ros_env, capture_output=True, text=True,
                          timeout=scaled(300), stdin=subprocess.DEVNULL)


def test_the_workspace_install_holds_the_package_its_messages_and_config(workspace, ros_env):
    res = sourced(workspace, ros_env, "python -c 'import copd_twin, copd_twin_msgs.msg, "
                  "copd_twin.model.config as c; print(copd_twin.__file__); "
                  "print(copd_twin_msgs.msg.__file__); print(c.config_dir())'")
    assert res.returncode == 0, res.stderr[-3000:]
    package, messages, config = res.stdout.split()
    install = workspace / "install"
    assert package.startswith(str(install / "copd_twin" / "lib"))
    assert messages.startswith(str(install / "copd_twin_msgs" / "lib"))
    assert config == str(install / "copd_twin" / "share" / "copd_twin" / "config")
    assert (install / "copd_twin" / "lib" / "copd_twin" / "copd-twin-process").is_file()


def test_the_twin_runs_from_the_workspace_install(workspace, ros_env):
    res = sourced(workspace, ros_env, "python -m copd_twin.cli launch --duration 5 "
                  "--mode lockstep --no-viz")
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-2000:]
    assert "done: 5 s sim" in res.stdout, res.stdout[-3000:]
    assert str(REPO_ROOT) not in res.stdout + res.stderr
