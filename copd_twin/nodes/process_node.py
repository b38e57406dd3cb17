"""The process block as a ROS node (all logic in :mod:`copd_twin.nodes.block_node`).

With ``drive_fio2`` (``drive_fico2``) true the inspired O2 (CO2) fraction comes from
``drive/fio2`` (``drive/fico2``), the drive node's validated device values
(:mod:`copd_twin.nodes.drive_node`), instead of the scenario: before each window the block's
scenario becomes :meth:`MeasuredSetting.scenario_for` the values received so far. A value acts
from its stamp if it arrived before its window was advanced, else from the next window (the
process monitors ``f_O2_m``, ``f_CO2_m`` record what was used). The topics keep their recent
values (transient local), so a restarted process gets the one in force.
"""

import math

from rcl_interfaces.msg import ParameterType

from ..model.process import Process, history_exhausted
from ..model.scenario import check_fico2, check_fio2
from ..streams.drive import MeasuredSetting
from ..streams.topics import DRIVEN_SETTINGS
from . import stream_codec as codec
from .block_node import BlockNode
from .parameters import declare
from .protocol import guarded, run_node

# driven setting (streams.topics.DRIVEN_SETTINGS) -> (its check, what it is)
CHECKS = {"fio2": (check_fio2, "inspired O2"), "fico2": (check_fico2, "inspired CO2")}


def first_step_at(t: float, dt: float) -> float:
    """Start [s] of the first block step at or after t: where a setting stamped t takes
    effect (a scenario step holds from its start on, Scenario._at; step j starts at j dt)."""
    j = max(0, math.ceil(t / dt))
    while j > 0 and (j - 1) * dt >= t:
        j -= 1
    while j * dt < t:
        j += 1
    return j * dt


class ProcessNode(BlockNode):
    def __init__(self, cli_args=None, restarts=None):
        super().__init__(Process, cli_args, restarts)
        self._clamped_seen = 0            # delay look-ups past the history, reported so far
        self.driven = {}                  # field -> MeasuredSetting
        for field, (device, topic) in DRIVEN_SETTINGS.items():
            what = CHECKS[field][1]
            if declare(self, f"drive_{field}", False, f"{what} from {topic} (the drive node) "
                       "instead of the scenario", ParameterType.PARAMETER_BOOL):
                self.driven[field] = MeasuredSetting(field)
                self.create_subscription(codec.device_class(device), topic,
                                         lambda msg, f=field: self.on_setting(f, msg),
                                         codec.QOS_SETTING)
                self.get_logger().info(f"{what} driven by '{self.resolve_topic_name(topic)}'")

    @guarded
    def on_setting(self, field: str, msg) -> None:
        topic, check = DRIVEN_SETTINGS[field][1], CHECKS[field][0]
        t = codec.from_time(msg.header.stamp)
        value = getattr(msg, field)
        try:
            check(value, topic)
            if not t >= 0.0:
                raise ValueError(f"{topic} at {t:g} s: before the run")
        except ValueError as e:
            self.report(f"rejected_{field}", f"{e} (at {t:g} s)")
            return
        self.driven[field].add(t, float(value))
        self.counts[f"{field}_settings"] += 1
        # the rule of the module docstring, told: windows before self.k are already advanced
        window = self.window_ns * 1e-9
        start = first_step_at(max(t, self.k * window), self.block.dt)
        self.get_logger().info(f"{topic} {value:g} stamped {t:.3f} s, received before "
                               f"window {self.k}: in force from {start:.3f} s")

    @property
    def checkpoint_first(self) -> bool:
        """Driven settings act from the first window not advanced when they arrive: a window
        advanced again after a restart could see one it did not see, so save first."""
        return bool(self.driven)

    def before_advance(self, k: int) -> None:
        self.check_delay_history(k)
        scenario = self.scenario
        for setting in self.driven.values():
            scenario = setting.scenario_for(scenario, k * self.window_ns * 1e-9)
        if self.driven:
            self.block.scenario = scenario

    def check_delay_history(self, k: int) -> None:
        """Report arterial look-ups that ran past the transport-delay history (clamped to its
        oldest sample by the kernel): never silent, though 0 in any run the history covers."""
        n = self.block.clamped_lookups
        if n < self._clamped_seen:                     # a retuned block counts afresh
            self._clamped_seen = 0
        if n > self._clamped_seen:
            self.report("delay_history_exhausted", f"window {k}: " + history_exhausted(
                n - self._clamped_seen, self.block.params.numerics.history))
            self._clamped_seen = n


def main(argv=None) -> int:
    return run_node(ProcessNode, "copd-twin-process", argv)


if __name__ == "__main__":
    raise SystemExit(main())
