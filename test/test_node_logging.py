"""The coordinator logs through one function at several severities (``Port.log``): rclpy's
logger refuses a call site that changes severity (it broke the clock node's ticks under load:
a 'waiting' info followed by a 'participants did not come up' error). A real rclpy logger."""
import pytest
from rclpy.logging import get_logger

from copd_twin.nodes.protocol import log_at


def test_one_function_logs_at_every_severity_in_any_order():
    logger = get_logger("log_at_test")
    for level in ("info", "warning", "error", "info", "error", "warning"):
        log_at(logger, level, f"a {level} line")


def test_rclpy_refuses_one_call_site_at_two_severities():
    """Why log_at exists: the shape it replaced raises."""
    logger = get_logger("log_at_refused")

    def log(level):
        getattr(logger, level)("x")
    log("info")
    with pytest.raises(ValueError, match="severity"):
        log("warning")
