"""Helpers shared by the stream tests (imported by test_streams*.py; not a pytest plugin)."""
import math
import pathlib

import numpy as np

from waiting import scaled

DATA = pathlib.Path(__file__).resolve().parent / "data" / "mimic2_wfdb"
SHORT = DATA / "s25047-2704-05-04-10-44n.hea"     # 72 samples, SpO2 < 90 % episodes
LONG = DATA / "s00001-2896-10-10-00-31n.hea"      # 1,936 samples, SpO2 >= 91.9 %


def write_bag(path, readings, topic_prefix="", shift=0.0):
    """Write readings as copd_twin_msgs messages into a rosbag2 MCAP folder (rosbags)."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from copd_twin.streams.msgtypes import typestore
    from copd_twin.streams.spec import DEVICES
    store = typestore()
    T = store.types
    conns = {}
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        for i, r in enumerate(readings):
            dev = DEVICES[r.device]
            name = f"copd_twin_msgs/msg/{dev.message}"
            if r.device not in conns:
                conns[r.device] = w.add_connection(f"{topic_prefix}/{dev.topic}", name,
                                                   typestore=store)
            t = r.t + shift
            ns = int(round(t * 1e9)) if math.isfinite(t) and t >= 0 else 0
            kw = {f: float(r.values.get(f, math.nan)) for f, _ in dev.scalars}
            kw.update({f: np.asarray(r.values.get(f, ()), dtype=np.float64)
                       for f, _ in dev.waveforms})
            if dev.waveforms:
                kw["sample_period"] = float(r.sample_period)
            header = T["std_msgs/msg/Header"](
                stamp=T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9),
                frame_id=r.source)
            msg = T[name](header=header, **kw)
            w.write(conns[r.device], i + 1, store.serialize_cdr(msg, name))


def follow_clock(node, ns):
    """For a test device script (a ``python -c`` subprocess): follow the twin's ``/<ns>/clock``
    on ``node`` and return ``wait_until(t)``, which spins until the sim time reaches t and
    returns it (a device stamps its readings with the twin's clock: one stamped more than
    max_future ahead is rightly rejected)."""
    import time
    import rclpy
    from rosgraph_msgs.msg import Clock
    from copd_twin.nodes.protocol import QOS_CLOCK
    now = [0.0]
    node.create_subscription(Clock, f"/{ns}/clock", lambda m: now.__setitem__(
        0, m.clock.sec + m.clock.nanosec * 1e-9), QOS_CLOCK)

    def wait_until(t, timeout=120.0):
        deadline = time.monotonic() + scaled(timeout)
        while now[0] < t:
            rclpy.spin_once(node, timeout_sec=0.01)
            assert time.monotonic() < deadline, f"the sim clock did not reach {t} s"
        return now[0]
    return wait_until


def wait_for_subscribers(node, publishers, n=1, timeout=60.0):
    """For a test device script: spin until each of ``publishers`` is matched by ``n`` readers
    (the nodes under test), so that nothing it sends is lost to discovery."""
    import time
    import rclpy
    deadline = time.monotonic() + scaled(timeout)
    while any(p.get_subscription_count() < n for p in publishers):
        rclpy.spin_once(node, timeout_sec=0.05)
        assert time.monotonic() < deadline, "no reader matched"
