"""The observer (monitor) node: the twin beside the patient, residuals and alerts.

Runs in the patient's (the twin's) namespace, on the twin's sim clock. Reads the measurement
topics ``measured/*`` (any live publisher or ``copd-twin replay``) and the twin's
``process/monitor``, ``actuator/monitor`` and ``blood_gases``; publishes per signal
``observer/<signal>`` (copd_twin_msgs/Observation: measured, predicted, residual), ``alerts``
(copd_twin_msgs/Alert) and ``diagnostics`` (counts per rejection reason and signal). All logic
is :class:`copd_twin.streams.observer.Observer`; this node only converts messages.

Parameters: ``config`` (streams YAML, '' = config/streams.yaml), ``qos`` (reliable |
best_effort, for the measurement subscriptions), ``preset`` (the model preset, for the
saturation curve's parameters), ``tick_period`` (wall s between stale / missing checks),
``exit_with_twin`` (stop when the twin's coordinator reports ``done``; default: run on).
"""

from __future__ import annotations

import json
import traceback

import numpy as np

from rcl_interfaces.msg import ParameterType
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter

from copd_twin_msgs.msg import Alert, BloodGases, Observation, SignalWindow
from diagnostic_msgs.msg import DiagnosticArray, KeyValue

from ..model.config import ConfigError, load_params
from ..streams import ros
from ..streams.alerts import ACTIVE, RAISED, load_config
from ..streams.observer import Observer
from ..streams.spec import DEVICES
from ..streams.topics import ALERTS_TOPIC, DIAGNOSTICS_TOPIC, observation_topic, \
    observed_signals
from ..streams.validate import diagnostic_statuses
from .common import CONTROL_TOPIC, COORDINATOR, QOS_STATUS_READER, run_node
from .parameters import declare, declare_double, declare_string

MONITORED_BLOCKS = ("process", "actuator")


class ObserverNode(Node):
    def __init__(self, name: str = "observer", namespace: str | None = None,
                 config: dict | None = None, use_sim_time: bool = True):
        kw = {"namespace": namespace} if namespace else {}
        super().__init__(name, parameter_overrides=[
            Parameter("use_sim_time", Parameter.Type.BOOL, use_sim_time)], **kw)
        path = declare_string(self, "config", "", "streams YAML ('' = config/streams.yaml)")
        qos = declare_string(self, "qos", "reliable",
                             "measurement subscriptions: reliable | best_effort")
        preset = declare_string(self, "preset", "healthy",
                                "model preset or YAML (the saturation curve's parameters)")
        tick = declare_double(self, "tick_period", 0.2,
                              "wall s between stale / missing stream checks", (0.01, 10.0))
        exit_with_twin = declare(self, "exit_with_twin", False,
                                 "stop when the twin's coordinator reports done",
                                 ParameterType.PARAMETER_BOOL)
        if qos not in ("reliable", "best_effort"):
            raise ConfigError(f"parameter qos: reliable or best_effort, got {qos!r}")
        self.config = config if config is not None else load_config(path or None)
        self.observer = Observer(self.config, load_params(preset or None).blood)
        self.internal_errors = 0
        self.finished = False          # run_node spins until this is True
        self.exit_code = 0
        self._wall = Clock(clock_type=ClockType.STEADY_TIME)
        self._prev_snapshot = None
        qos_in = ros.QOS_MEASURED if qos == "reliable" else ros.QOS_MEASURED_BEST_EFFORT

        self.obs_pubs = {s: self.create_publisher(Observation, observation_topic(s),
                                                  ros.QOS_OBSERVATION)
                         for s in observed_signals()}
        self.alert_pub = self.create_publisher(Alert, ALERTS_TOPIC, ros.QOS_ALERTS)
        self.diag_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC,
                                              ros.QOS_DIAGNOSTICS)
        for device in DEVICES:
            self.create_subscription(ros.device_class(device), DEVICES[device].topic,
                                     lambda msg, d=device: self.on_measurement(d, msg), qos_in)
        for block in MONITORED_BLOCKS:
            self.create_subscription(SignalWindow, f"{block}/monitor", self.on_monitor,
                                     ros.QOS_MONITOR)
        self.create_subscription(BloodGases, "blood_gases", self.on_blood_gases,
                                 ros.QOS_MONITOR)
        period = float(self.config["observer"].get("diagnostics_period", 1.0))
        self.create_timer(period, self.publish_diagnostics, clock=self._wall)
        self.create_timer(tick, self.on_tick, clock=self._wall)
        if exit_with_twin:
            self.create_subscription(KeyValue, CONTROL_TOPIC, self.on_twin_status,
                                     QOS_STATUS_READER)
        self.get_logger().info(f"observing {len(DEVICES)} measurement topics under "
                               f"'{self.get_namespace()}'")

    # --- callbacks (never raise: a bug is counted and shown on diagnostics) -------------------
    def _guard(self, fn, *args):
        try:
            fn(*args)
        except Exception:  # noqa: BLE001
            self.internal_errors += 1
            if self.internal_errors <= 5:
                self.get_logger().error(traceback.format_exc())

    def now(self) -> float | None:
        """The twin's clock [s], or None before the first /clock (no clock checks then)."""
        ns = self.get_clock().now().nanoseconds
        return ns * 1e-9 if ns > 0 else None

    def on_measurement(self, device: str, msg) -> None:
        self._guard(self._measurement, device, msg)

    def _measurement(self, device: str, msg) -> None:
        obs, alerts = self.observer.on_reading(ros.msg_to_reading(device, msg), self.now())
        self._publish(obs, alerts)

    def on_monitor(self, msg: SignalWindow) -> None:
        self._guard(self._monitor, msg)

    def _monitor(self, msg: SignalWindow) -> None:
        w = msg.window
        obs, alerts = self.observer.on_window(msg.block, ros.from_time(w.stamp), w.sample_period,
                                              list(msg.names), _array(msg.data))
        self._publish(obs, alerts)

    def on_blood_gases(self, msg: BloodGases) -> None:
        w = msg.window
        self._guard(self.observer.on_window, "blood_gases", ros.from_time(w.stamp),
                    w.sample_period, ["hco3_sa"], _array(msg.hco3_sa)[None, :])

    def on_tick(self) -> None:
        now = self.now()
        if now is not None:
            self._guard(lambda: self._publish([], self.observer.on_tick(now)))

    def _publish(self, obs: list, alerts: list) -> None:
        for o in obs:
            self.obs_pubs[o.signal].publish(ros.observation_msg(o))
        for a in alerts:
            self.alert_pub.publish(ros.alert_msg(a))
            if a.state != ACTIVE:
                self.get_logger().info(f"alert {a.name} "
                                       f"{'raised' if a.state == RAISED else 'cleared'}: {a.text}")

    def on_twin_status(self, msg: KeyValue) -> None:
        """exit_with_twin: stop once the twin's coordinator reports the end of its run."""
        if msg.key == COORDINATOR and json.loads(msg.value).get("state") == "done":
            self.publish_diagnostics()
            self.finished = True

    def close(self) -> None:
        self.publish_diagnostics()

    def publish_diagnostics(self) -> None:
        statuses = diagnostic_statuses(self.observer.counts, f"{self.get_name()}",
                                       f"copd_twin{self.get_namespace().rstrip('/')}",
                                       self._prev_snapshot)
        self._prev_snapshot = self.observer.counts.snapshot()
        if self.internal_errors:
            statuses.append({"name": f"{self.get_name()}/internal", "level": 2,
                             "message": f"{self.internal_errors} callback errors",
                             "values": {"errors": str(self.internal_errors)}})
        if statuses:
            now = self.now()
            self.diag_pub.publish(ros.diagnostic_array(statuses, now or 0.0))


def _array(data) -> np.ndarray:
    return np.frombuffer(data, dtype=np.float64) if len(data) else np.zeros(0)


def main(argv=None) -> int:
    return run_node(ObserverNode, "copd-twin-observer", argv)


if __name__ == "__main__":
    raise SystemExit(main())
