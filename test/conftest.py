"""Shared fixtures for tests that run ROS 2 processes from the project's venv.

Tests that talk over DDS start the venv's interpreter as a subprocess with ``env=ros_env``: a
clean environment (no PYTHONPATH, LD_LIBRARY_PATH, AMENT_PREFIX_PATH, nothing sourced), a
ROS_DOMAIN_ID of this test run's own, and discovery kept on this machine. So tests do not hear
other runs or a twin running beside them, and they prove the venv works with no setup at all.
"""
import os
import pathlib
import signal
import subprocess
import sys
import time

import pytest

REPO_ROOT = pathlib.Path(__file__).resolve().parent.parent
VENV = REPO_ROOT / '.venv'
VENV_PYTHON = VENV / 'bin' / 'python'

# Linux leaves ROS domains 0-101 free of the ephemeral port range; keep 0-19 for people.
_DOMAIN_ID = 20 + os.getpid() % 80


def _clean_ros_env():
    """Environment for ROS subprocesses: nothing inherited but HOME and a plain PATH."""
    return {
        'PATH': f"{VENV / 'bin'}:/usr/bin:/bin",
        'HOME': os.environ.get('HOME', '/root'),
        'LANG': 'C.UTF-8',
        'PYTHONUNBUFFERED': '1',
        'ROS_DOMAIN_ID': str(_DOMAIN_ID),
        'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
    }


@pytest.fixture(scope='session')
def venv_python():
    """Path of .venv/bin/python (made by scripts/setup.sh)."""
    if not VENV_PYTHON.exists():
        pytest.fail(f'{VENV_PYTHON} is missing: run `bash scripts/setup.sh` first')
    return str(VENV_PYTHON)


@pytest.fixture
def ros_env():
    """A fresh copy of the clean ROS environment dict (safe to modify in a test)."""
    return _clean_ros_env()


def run_python(venv_python, code, env, timeout=20.0):
    """Run ``code`` with the venv's interpreter in ``env``; return the CompletedProcess."""
    return subprocess.run([venv_python, '-c', code], env=env, cwd='/', capture_output=True,
                          text=True, timeout=timeout, stdin=subprocess.DEVNULL)


def pytest_report_header(config):
    return [f'ros_env: ROS_DOMAIN_ID={_DOMAIN_ID} ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST',
            f'venv python: {VENV_PYTHON} (tests run by {sys.executable})']


def pytest_configure(config):
    config.addinivalue_line('markers', 'slow: takes minutes (e.g. the headless-browser check '
                                       'of the web viewer); deselect with -m "not slow"')


class Procs:
    """Subprocesses of one test, stopped (SIGINT, then SIGKILL) whatever happens."""

    def __init__(self, python, env):
        self.python, self.env, self.procs = python, env, []

    def start(self, *args, name=""):
        p = subprocess.Popen([self.python, *args], env=self.env, cwd=REPO_ROOT,
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                             stdin=subprocess.DEVNULL, start_new_session=True)
        p.name = name or args[0]
        self.procs.append(p)
        return p

    def wait_line(self, p, word, timeout=60.0):
        """Read p's output until a line contains ``word`` (fails on timeout or exit)."""
        t0 = time.monotonic()
        seen = []
        while time.monotonic() - t0 < timeout:
            line = p.stdout.readline()
            seen.append(line)
            if word in line:
                return
            if p.poll() is not None and not line:
                break
        pytest.fail(f"no '{word}': {''.join(seen)[-2000:]}")

    def wait(self, p, timeout):
        try:
            out, _ = p.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.stop(p)
            out, _ = p.communicate()
            pytest.fail(f"{p.name} did not finish within {timeout} s:\n{out[-3000:]}")
        p.output = out
        return p.returncode

    def stop(self, p, sig=signal.SIGINT, grace=10.0):
        if p.poll() is None:
            os.killpg(p.pid, sig)
            try:
                p.wait(grace)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()

    def close(self, grace=5.0):
        for p in self.procs:
            self.stop(p, grace=grace)
            if p.stdout and not p.stdout.closed:
                p.stdout.close()


@pytest.fixture
def procs(venv_python, ros_env):
    ps = Procs(venv_python, ros_env)
    yield ps
    ps.close()
