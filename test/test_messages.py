"""Smoke test of the install: copd_twin_msgs types from .venv, used over real DDS.

Every ROS process here is a subprocess of .venv/bin/python in the clean ``ros_env``, so the test
also proves that scripts/setup.sh leaves a venv that needs no environment variables.
"""
import json
import pathlib
import re
import subprocess
import textwrap

from conftest import REPO_ROOT, run_python
from waiting import scaled

MSG_DIR = REPO_ROOT / 'msg'
TIMEOUT = scaled(60.0)  # s, outer bound for each subprocess

# rosidl's C type of a .msg field type, as reported by get_fields_and_field_types()
_PRIMITIVES = {'float64': 'double', 'float32': 'float', 'string': 'string'}


def _msg_fields(path):
    """Field names and types of a .msg file, in order (comments and constants skipped)."""
    fields = []
    for line in pathlib.Path(path).read_text().splitlines():
        line = line.split('#', 1)[0].strip()
        if not line or '=' in line:
            continue
        ftype, name = line.split()[:2]
        fields.append((name, ftype))
    return fields


def _rosidl_type(ftype):
    """Type string rclpy reports for a .msg field type (enough for the types used here)."""
    seq = ftype.endswith('[]')
    base = ftype[:-2] if seq else ftype
    if '/' not in base and base[0].isupper():  # a type of this package
        base = f'copd_twin_msgs/{base}'
    else:
        base = _PRIMITIVES.get(base, base)
    return f'sequence<{base}>' if seq else base


def test_generated_types_match_msg_files(venv_python, ros_env):
    """Every msg/*.msg is importable from the venv and has the fields its file declares.

    A failure here after editing msg/ usually means scripts/setup.sh was not run again.
    """
    names = sorted(p.stem for p in MSG_DIR.glob('*.msg'))
    assert names, 'no msg/*.msg files'
    code = textwrap.dedent(f"""
        import json, os
        import copd_twin_msgs.msg as m
        assert 'PYTHONPATH' not in os.environ and 'AMENT_PREFIX_PATH' not in os.environ
        print(json.dumps({{n: getattr(m, n).get_fields_and_field_types() for n in {names!r}}}))
    """)
    proc = run_python(venv_python, code, ros_env, timeout=60.0)
    assert proc.returncode == 0, proc.stderr
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    for name in names:
        want = {fname: _rosidl_type(ftype) for fname, ftype in _msg_fields(MSG_DIR / f'{name}.msg')}
        assert got[name] == want, f'{name}: generated fields differ from msg/{name}.msg'


_PUBLISHER = """
import sys, time
import numpy as np
import rclpy
from rclpy.node import Node
from copd_twin_msgs.msg import BloodGases

N = 16
rclpy.init()
try:
    node = Node('test_blood_gases_pub')
    pub = node.create_publisher(BloodGases, 'test_blood_gases', 10)
    msg = BloodGases()
    msg.window.stamp.sec, msg.window.stamp.nanosec = 12, 500_000_000
    msg.window.index, msg.window.sample_period, msg.window.n_samples = 1250, 0.01, N
    t = np.arange(N) * 0.01
    msg.p_o2_sa = 95.0 + np.sin(t)
    msg.p_co2_sa = np.full(N, 40.0)
    msg.hco3_sa = np.linspace(0.024, 0.025, N)
    msg.p_o2_b = 35.0 + t
    msg.p_co2_b = 48.0 - t
    msg.hco3_b = np.full(N, 0.0255)
    msg.arterial_delay = np.full(N, 7.5)
    deadline = time.monotonic() + float(sys.argv[1])
    while time.monotonic() < deadline:  # until the test stops this process
        if pub.get_subscription_count() > 0:
            pub.publish(msg)
        time.sleep(0.05)
finally:
    rclpy.try_shutdown()
"""

_SUBSCRIBER = """
import json, sys, time
import rclpy
from rclpy.node import Node
from copd_twin_msgs.msg import BloodGases

FIELDS = ['p_o2_sa', 'p_co2_sa', 'hco3_sa', 'p_o2_b', 'p_co2_b', 'hco3_b', 'arterial_delay']
rclpy.init()
try:
    node = Node('test_blood_gases_sub')
    got = []
    node.create_subscription(BloodGases, 'test_blood_gases', got.append, 10)
    print('ready', flush=True)
    deadline = time.monotonic() + float(sys.argv[1])
    while not got and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.1)
    if not got:
        sys.exit('no BloodGases message received')
    m = got[0]
    w = m.window
    out = {'stamp': [w.stamp.sec, w.stamp.nanosec], 'index': w.index,
           'sample_period': w.sample_period, 'n_samples': w.n_samples}
    out.update({f: list(getattr(m, f)) for f in FIELDS})
    print(json.dumps(out), flush=True)
finally:
    rclpy.try_shutdown()
"""


def test_blood_gases_pub_sub_over_dds(venv_python, ros_env):
    """A BloodGases message filled from numpy arrays crosses between two processes."""
    sub = subprocess.Popen([venv_python, '-c', _SUBSCRIBER, str(TIMEOUT - 5)], env=ros_env,
                           cwd='/', stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True)
    pub = subprocess.Popen([venv_python, '-c', _PUBLISHER, str(TIMEOUT)], env=ros_env, cwd='/',
                           stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                           stderr=subprocess.PIPE, text=True)
    try:
        out, err = sub.communicate(timeout=TIMEOUT)
    finally:
        for proc in (sub, pub):
            if proc.poll() is None:
                proc.terminate()
        pub_err = pub.communicate(timeout=scaled(30))[1]
        if sub.poll() is None:
            sub.kill()
    assert sub.returncode == 0, f'subscriber: {err}\npublisher: {pub_err}'
    got = json.loads(out.strip().splitlines()[-1])

    import numpy as np  # the expected values, computed as the publisher does
    n = 16
    t = np.arange(n) * 0.01
    assert got['stamp'] == [12, 500_000_000]
    assert (got['index'], got['sample_period'], got['n_samples']) == (1250, 0.01, n)
    np.testing.assert_array_equal(got['p_o2_sa'], 95.0 + np.sin(t))
    np.testing.assert_array_equal(got['p_co2_sa'], np.full(n, 40.0))
    np.testing.assert_array_equal(got['hco3_sa'], np.linspace(0.024, 0.025, n))
    np.testing.assert_array_equal(got['p_o2_b'], 35.0 + t)
    np.testing.assert_array_equal(got['p_co2_b'], 48.0 - t)
    np.testing.assert_array_equal(got['hco3_b'], np.full(n, 0.0255))
    np.testing.assert_array_equal(got['arterial_delay'], np.full(n, 7.5))


def test_ros_env_is_clean_and_isolated(ros_env):
    """The fixture other tests reuse: own domain, localhost discovery, nothing sourced."""
    assert 20 <= int(ros_env['ROS_DOMAIN_ID']) < 100
    assert ros_env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    for var in ('PYTHONPATH', 'LD_LIBRARY_PATH', 'AMENT_PREFIX_PATH', 'CMAKE_PREFIX_PATH'):
        assert var not in ros_env
    assert re.fullmatch(r'[^:]+/\.venv/bin:/usr/bin:/bin', ros_env['PATH'])
