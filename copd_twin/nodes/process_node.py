"""The process block as a ROS node (all logic in :mod:`copd_twin.nodes.block_node`).

With ``drive_fio2`` true the inspired O2 fraction comes from ``drive/fio2`` (the drive node's
validated device settings, :mod:`copd_twin.nodes.drive_node`) instead of the scenario: before
each window the block's scenario becomes :meth:`MeasuredFiO2.scenario_for` the settings
received so far. A setting acts from its stamp if it arrived before its window was advanced,
else from the next window (the process monitor ``f_O2_m`` records what was used). The topic
keeps its recent settings (transient local), so a restarted process gets the one in force.
"""


from copd_twin_msgs.msg import InspiredOxygen
from rcl_interfaces.msg import ParameterType

from ..model.process import Process
from ..model.scenario import check_fio2
from . import stream_codec as codec
from ..streams.drive import MeasuredFiO2
from ..streams.topics import DRIVE_FIO2_TOPIC
from .block_node import BlockNode
from .protocol import guarded, run_node
from .parameters import declare


class ProcessNode(BlockNode):
    def __init__(self):
        super().__init__(Process)
        self.fio2 = None
        if declare(self, "drive_fio2", False, "inspired O2 from drive/fio2 (the drive node) "
                   "instead of the scenario", ParameterType.PARAMETER_BOOL):
            self.fio2 = MeasuredFiO2()
            self.create_subscription(InspiredOxygen, DRIVE_FIO2_TOPIC, self.on_fio2,
                                     codec.QOS_SETTING)
            self.get_logger().info(f"inspired O2 driven by "
                                   f"'{self.resolve_topic_name(DRIVE_FIO2_TOPIC)}'")

    @guarded
    def on_fio2(self, msg: InspiredOxygen) -> None:
        t = codec.from_time(msg.header.stamp)
        try:
            check_fio2(msg.fio2, "drive/fio2")
            if not t >= 0.0:
                raise ValueError(f"drive/fio2 at {t:g} s: before the run")
        except ValueError as e:
            self.report("rejected_fio2", f"{e} (at {t:g} s)")
            return
        self.fio2.add(t, float(msg.fio2))
        self.counts["fio2_settings"] += 1
        # the rule of the module docstring, told: windows before self.k are already advanced
        window = self.window_ns * 1e-9
        self.get_logger().info(f"drive/fio2 {msg.fio2:g} stamped {t:.3f} s, received before "
                               f"window {self.k}: in force from {max(t, self.k * window):.3f} s")

    def before_advance(self, k: int) -> None:
        if self.fio2 is not None:
            self.block.scenario = self.fio2.scenario_for(self.scenario,
                                                         k * self.window_ns * 1e-9)


def main(argv=None) -> int:
    return run_node(ProcessNode, "copd-twin-process", argv)


if __name__ == "__main__":
    raise SystemExit(main())
