"""Shared fixtures for tests that run ROS 2 processes from the project's venv.

Tests that talk over DDS start the venv's interpreter as a subprocess with ``env=ros_env``: a
clean environment (no PYTHONPATH, LD_LIBRARY_PATH, AMENT_PREFIX_PATH, nothing sourced), a
ROS_DOMAIN_ID of this test run's own, and discovery kept on this machine. So tests do not hear
other runs or a twin running beside them, and they prove the venv works with no setup at all.
"""
import os
import pathlib
import subprocess
import sys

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
