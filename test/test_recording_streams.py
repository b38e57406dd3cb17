"""Measurement streams are observed (`launch --observe`) and recorded beside the twin
(`launch --record`): the readings, the observer's predictions and residuals, read back with
rosbags' AnyReader with their custom types."""

import subprocess
import textwrap
import time

from conftest import REPO_ROOT, VENV
from test_distributed import read_bag, wait_for_line

PUBLISHER = textwrap.dedent("""
    import sys, time
    import rclpy
    from copd_twin_msgs.msg import PulseOximetry
    from copd_twin.streams.ros import QOS_MEASURED
    sys.path.insert(0, "test")
    from streams_helpers import follow_clock
    rclpy.init()
    node = rclpy.create_node("oximeter")
    pub = node.create_publisher(PulseOximetry, f"/{sys.argv[1]}/measured/pulse_oximetry",
                                QOS_MEASURED)
    wait_until = follow_clock(node, sys.argv[1])
    deadline = time.monotonic() + 20
    while pub.get_subscription_count() < 2 and time.monotonic() < deadline:  # recorder, observer
        rclpy.spin_once(node, timeout_sec=0.05)
    for i, spo2 in enumerate((97.0, 95.0, 93.0)):
        wait_until(2 + i, timeout=20)                           # a device stamps with the clock
        m = PulseOximetry(spo2=spo2, pulse_rate=70.0 + i)
        m.header.stamp.sec = 2 + i
        pub.publish(m)
    time.sleep(1.0)
    node.destroy_node()
    rclpy.try_shutdown()
""")


def test_measurement_streams_are_recorded_with_the_twin(ros_env, tmp_path):
    ns = "recstreams"
    bag = tmp_path / "session.mcap"
    launch = subprocess.Popen(
        [str(VENV / "bin" / "copd-twin"), "launch", "--duration", "12", "--mode", "realtime",
         "--rate", "2", "--namespace", ns, "--record", str(bag), "--no-viz", "--observe"],
        env=ros_env, cwd=REPO_ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        stdin=subprocess.DEVNULL, text=True)
    try:
        wait_for_line(launch, r"running \d+ windows", 90)
        pub = subprocess.run([str(VENV / "bin" / "python"), "-c", PUBLISHER, ns], env=ros_env,
                             cwd=REPO_ROOT, capture_output=True, text=True, timeout=60)
        assert pub.returncode == 0, pub.stderr[-2000:]
        out, _ = launch.communicate(timeout=90)
    finally:
        if launch.poll() is None:
            launch.kill()
            time.sleep(0.5)
    assert launch.returncode == 0, out[-3000:]
    windows, other = read_bag(bag)
    readings = other[f"/{ns}/measured/pulse_oximetry"]
    assert [m.spo2 for _, m in readings] == [97.0, 95.0, 93.0]
    assert len(windows[f"/{ns}/sensed_gases"]) == 12          # the twin is in the same bag
    obs = [m for _, m in other[f"/{ns}/observer/spo2"] if m.status != m.PREDICTION]
    assert [o.measured for o in obs] == [97.0, 95.0, 93.0]
    for o in obs:                           # the twin's SpO2 and the residual beside each
        assert 90.0 < o.predicted < 100.0 and abs(o.residual - (o.measured - o.predicted)) < 1e-9
