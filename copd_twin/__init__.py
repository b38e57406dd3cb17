"""copd_twin: a ROS 2 digital twin of the cardio-respiratory system in COPD.

The physiology (Kurian et al., ACS Omega 2023) lives in :mod:`copd_twin.model`, free of ROS and
Rerun; the ROS 2 nodes in :mod:`copd_twin.nodes` are thin adapters around it.
"""

__version__ = "0.1.0"
