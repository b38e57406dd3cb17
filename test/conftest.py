"""Shared fixtures for tests that run ROS 2 processes from the project's venv.

Tests that talk over DDS start the venv's interpreter as a subprocess with ``env=ros_env``: a
clean environment (no PYTHONPATH, LD_LIBRARY_PATH, AMENT_PREFIX_PATH, nothing sourced), a
ROS_DOMAIN_ID of this test run's own, and discovery kept on this machine. So tests do not hear
other runs or a twin running beside them, and they prove the venv works with no setup at all.
"""
import os
import pathlib
import re
import signal
import subprocess
import sys
import tempfile

import pytest

REPO_ROOT = pathlib.Path(__file__).resolve().parent.parent
VENV = REPO_ROOT / '.venv'
VENV_PYTHON = VENV / 'bin' / 'python'

from waiting import finish, scaled, wait_for_line


# Linux leaves ROS domains 0-101 free of the ephemeral port range; 0-19 are kept for people.
# A test run claims a block of 8 (one domain per pytest-xdist worker) with a lock file held for
# the whole run, so that concurrent runs on one machine (two checkouts, CI beside a developer)
# never hear each other's twins.
DOMAIN_BLOCKS, BLOCK_SIZE = 10, 8
_LOCKS = pathlib.Path(tempfile.gettempdir()) / 'copd_twin_test_domains'
_held = []


def _claim_domain_block() -> int:
    import fcntl
    _LOCKS.mkdir(exist_ok=True)
    for block in range(DOMAIN_BLOCKS):
        f = open(_LOCKS / f'{block}.lock', 'w')
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.close()
            continue
        _held.append(f)                          # released when this process exits
        return block
    raise RuntimeError(f'all {DOMAIN_BLOCKS} ROS domain blocks of the tests are in use '
                       f'(locks in {_LOCKS}): too many test runs at once')


def _domain_id() -> int:
    """This test process's own ROS domain: its run's block, its worker's place in it."""
    block = int(os.environ['COPD_TWIN_TEST_DOMAIN_BLOCK'])
    worker = os.environ.get('PYTEST_XDIST_WORKER', 'gw0')
    return 20 + block * BLOCK_SIZE + int(worker[2:]) % BLOCK_SIZE


def _clean_ros_env():
    """Environment for ROS subprocesses: nothing inherited but HOME, a plain PATH and the
    tests' timeout factor."""
    return {
        'PATH': f"{VENV / 'bin'}:/usr/bin:/bin",
        'HOME': os.environ.get('HOME', '/root'),
        'LANG': 'C.UTF-8',
        'PYTHONUNBUFFERED': '1',
        'ROS_DOMAIN_ID': str(_domain_id()),
        'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
        'COPD_TWIN_TIMEOUT_FACTOR': os.environ.get('COPD_TWIN_TIMEOUT_FACTOR', '1'),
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


def run_python(venv_python, code, env, timeout=60.0, args=(), cwd='/'):
    """Run ``code`` (with ``args`` as sys.argv[1:]) with the interpreter ``venv_python`` in
    ``env`` (None: this process's) from ``cwd``; return the CompletedProcess (``timeout`` is an
    outer bound, scaled for the machine)."""
    return subprocess.run([venv_python, '-c', code, *args], env=env, cwd=cwd,
                          capture_output=True, text=True, timeout=scaled(timeout),
                          stdin=subprocess.DEVNULL)


def pytest_report_header(config):
    return [f'ros_env: ROS_DOMAIN_ID={_domain_id()} ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST',
            f'venv python: {VENV_PYTHON} (tests run by {sys.executable})']


# The kernels every worker needs (the loop's, the reference solver's and the PH scan's; the
# ward's), loaded or compiled into the disk cache once before the workers start, in two
# processes at once (a fresh clone: ~35 s instead of ~65 s in one): else every worker and the
# node processes of the first ROS tests compile the same kernels at once under the suite's load.
PREWARM = ("""
from copd_twin.model.config import load_params
from copd_twin.model.loop import ClosedLoop
from copd_twin.model.reference import Reference
from copd_twin.model.scenario import Scenario
from copd_twin.model.params import Circulation
from copd_twin.studies.ph_scan import circulation_run
ClosedLoop().run(1.0, record=False)
Reference(load_params('healthy'), Scenario(duration=1.0)).advance(10)
circulation_run(Circulation(), duration=0.1, last=0.05)
""", """
from copd_twin.model.params import Params
from copd_twin.model.ward import Ward
Ward([Params(), Params()], threads=1).run(1.0, record=False)
""")


def _prewarm() -> None:
    procs = [subprocess.Popen([str(VENV_PYTHON), '-c', code], cwd=REPO_ROOT,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                              stdin=subprocess.DEVNULL) for code in PREWARM]
    for p in procs:
        _, err = p.communicate()
        if p.returncode != 0:         # the tests that need the kernels report it
            print(f'conftest: warming the kernels failed: {err[-500:]}')


@pytest.hookimpl(optionalhook=True)      # pytest -p no:xdist knows no such hook
def pytest_xdist_auto_num_workers(config):
    """``-n auto``: one worker more than the cores. Many integration tests wait on DDS
    discovery and on realtime runs with a core idle; on the 2-core machine three workers took
    the suite from 16 to 13.5 min (two: 960 s, three: 805 s, same head)."""
    return (os.cpu_count() or 1) + 1


def pytest_configure(config):
    # the controller (or a run without xdist) claims the block; xdist workers, started after
    # this, inherit it through the environment
    if 'PYTEST_XDIST_WORKER' not in os.environ:
        os.environ['COPD_TWIN_TEST_DOMAIN_BLOCK'] = str(_claim_domain_block())
        if VENV_PYTHON.exists():
            _prewarm()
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
        """Read p's output until a line contains ``word`` (fails on exit or after the
        scaled ``timeout``)."""
        return wait_for_line(p, re.escape(word), timeout)

    def wait(self, p, timeout):
        """Wait for p to exit by itself (its output in ``p.output``); its exit status."""
        p.output = finish(p, timeout)
        return p.returncode

    def stop(self, p, sig=signal.SIGINT, grace=10.0):
        if p.poll() is None:
            os.killpg(p.pid, sig)
            try:
                p.wait(scaled(grace))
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


# --- several hosts: two network namespaces joined by a veth pair (test_reliability, test_fleet)
def _ip(*args):
    return subprocess.run(['ip', *args], capture_output=True, text=True, timeout=10)


@pytest.fixture
def two_hosts():
    """Network namespaces A (10.231.x.1) and B (.2) joined by a veth pair, removed after."""
    import shutil
    tag = os.getpid() % 10000
    a, b, net = f'ctA{tag}', f'ctB{tag}', f'10.{231}.{tag % 250}'
    if shutil.which('ip') is None or os.geteuid() != 0:
        pytest.skip('needs root and iproute2 (ip netns) to make two network namespaces')
    res = _ip('netns', 'add', a)
    if res.returncode != 0:
        pytest.skip(f'cannot create network namespaces: {res.stderr.strip()}')
    try:
        steps = [('netns', 'add', b),
                 ('link', 'add', f'v{a}', 'type', 'veth', 'peer', 'name', f'v{b}'),
                 ('link', 'set', f'v{a}', 'netns', a), ('link', 'set', f'v{b}', 'netns', b),
                 ('-n', a, 'addr', 'add', f'{net}.1/24', 'dev', f'v{a}'),
                 ('-n', b, 'addr', 'add', f'{net}.2/24', 'dev', f'v{b}'),
                 ('-n', a, 'link', 'set', f'v{a}', 'up'), ('-n', b, 'link', 'set', f'v{b}', 'up'),
                 ('-n', a, 'link', 'set', 'lo', 'up'), ('-n', b, 'link', 'set', 'lo', 'up')]
        for step in steps:
            res = _ip(*step)
            if res.returncode != 0:
                pytest.skip(f'cannot set up the veth pair (ip {" ".join(step)}): '
                            f'{res.stderr.strip()}')
        yield (a, f'{net}.1'), (b, f'{net}.2')
    finally:
        _ip('netns', 'del', a)
        _ip('netns', 'del', b)
