"""The recorder's check of the lockstep /clock (nodes.recorder_node): values skipped are
reported as a gap (lost with a killed coordinator), consecutive ones, realtime ticks and the
clock before the run's status are not."""
import types

from copd_twin.nodes.recorder_node import RecorderNode

W = 1_000_000_000


def _recorder(mode, last_clock, run=True):
    reports = []
    rec = types.SimpleNamespace(run_info={"mode": mode, "window_ns": W} if run else None,
                                last_clock=last_clock,
                                report=lambda reason, text: reports.append((reason, text)))
    return rec, reports


def test_a_lockstep_clock_that_skips_windows_is_reported_as_a_gap():
    rec, reports = _recorder("lockstep", 9 * W)
    RecorderNode.check_clock_gap(rec, 26 * W)
    assert reports == [("gap", "/clock 10-25 s never arrived (lost with their writer); "
                               "recorded without them")]


def test_consecutive_realtime_and_early_clocks_are_not_gaps():
    for mode, last, ns, run in (("lockstep", 9 * W, 10 * W, True),
                                ("realtime", 9 * W, 60 * W, True),
                                ("lockstep", -1, 26 * W, True),
                                ("lockstep", 9 * W, 26 * W, False)):
        rec, reports = _recorder(mode, last, run)
        RecorderNode.check_clock_gap(rec, ns)
        assert reports == [], (mode, last, ns, run)
