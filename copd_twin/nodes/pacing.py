"""How a twin's clock may be paced: the coordinator's modes and realtime rates.

Standard library only: the launcher and the fleet check their options against these before
they start a coordinator (:mod:`copd_twin.nodes.clock_node`), without loading ROS.
"""

MODES = ("lockstep", "realtime")

# realtime pacing the coordinator accepts [sim s per wall s]: from a 1000-fold slow motion to
# the 10^4 beyond which a window's physics outruns its wall-time slot on any machine
RATE_RANGE = (1e-3, 1e4)
