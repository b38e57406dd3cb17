"""The actuator block as a ROS node (all logic in :mod:`copd_twin.nodes.block_node`)."""

from ..model.actuator import Actuator
from .block_node import main as block_main


def main(argv=None) -> int:
    return block_main(Actuator, argv)


if __name__ == "__main__":
    raise SystemExit(main())
