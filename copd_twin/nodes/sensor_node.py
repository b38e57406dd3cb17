"""The sensor block as a ROS node (all logic in :mod:`copd_twin.nodes.block_node`)."""

from ..model.sensor import Sensor
from .block_node import main as block_main


def main(argv=None) -> int:
    return block_main(Sensor, argv)


if __name__ == "__main__":
    raise SystemExit(main())
