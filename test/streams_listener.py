"""Test helper run as a subprocess: records the observer's outputs of one namespace as JSON.

    python streams_listener.py NS OUT.json MAX_WALL_S [--until-done]

Subscribes to ``NS/observer/<signal>``, ``NS/alerts`` and ``NS/diagnostics``; writes
``{"observations": [...], "alerts": [...], "diagnostics": {name: {key: value}}}`` when the
twin's coordinator reports done (``--until-done``, plus 2 s), on SIGINT/SIGTERM or after
MAX_WALL_S. Prints ``ready`` once its subscriptions exist.
"""
import json
import signal
import sys
import time

import rclpy
from rclpy.node import Node

from copd_twin.streams import ros
from copd_twin.streams.topics import observation_topic, observed_signals


def main():
    ns, out, max_wall = sys.argv[1], sys.argv[2], float(sys.argv[3])
    until_done = "--until-done" in sys.argv
    stop = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda s, f: stop.append(s))
    rclpy.init(args=["listener"], signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    from copd_twin_msgs.msg import Alert, Observation
    from diagnostic_msgs.msg import DiagnosticArray, KeyValue
    from copd_twin.nodes.common import CONTROL_TOPIC, QOS_STATUS_READER
    node = Node("listener", namespace="/" + ns)
    data = {"observations": [], "alerts": [], "diagnostics": {}}
    done = []

    def on_obs(m):
        data["observations"].append({
            "signal": m.signal, "status": int(m.status), "t": ros.from_time(m.header.stamp),
            "measured": m.measured, "predicted": m.predicted, "residual": m.residual,
            "t_pred": ros.from_time(m.prediction_stamp), "wall": time.time()})

    def on_alert(m):
        data["alerts"].append({"name": m.name, "state": int(m.state), "value": m.value,
                               "t": ros.from_time(m.header.stamp), "text": m.text})

    def on_diag(m):
        for s in m.status:
            data["diagnostics"][s.name] = {kv.key: kv.value for kv in s.values}

    def on_status(m):
        if m.key == "clock" and json.loads(m.value).get("state") == "done" and not done:
            done.append(time.monotonic())

    for s in observed_signals():
        node.create_subscription(Observation, observation_topic(s), on_obs, ros.QOS_OBSERVATION)
    node.create_subscription(Alert, "alerts", on_alert, ros.QOS_ALERTS)
    node.create_subscription(DiagnosticArray, "diagnostics", on_diag, ros.QOS_DIAGNOSTICS)
    node.create_subscription(KeyValue, CONTROL_TOPIC, on_status, QOS_STATUS_READER)
    print("ready", flush=True)
    t0 = time.monotonic()
    while not stop and time.monotonic() - t0 < max_wall:
        rclpy.spin_once(node, timeout_sec=0.05)
        if until_done and done and time.monotonic() - done[0] > 2.0:
            break
    with open(out, "w") as f:
        json.dump(data, f)
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == "__main__":
    main()
