"""The controller block as a ROS node (all logic in :mod:`copd_twin.nodes.block_node`)."""

from ..model.controller import Controller
from .block_node import main as block_main


def main(argv=None) -> int:
    return block_main(Controller, argv)


if __name__ == "__main__":
    raise SystemExit(main())
