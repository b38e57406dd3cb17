"""How a node's process ends after its run: a teardown deadline that the kernel enforces.

A node that reported 'done' has nothing left to lose (recordings and checkpoints closed), yet
under load its teardown (destroying the node and the DDS participant, the interpreter's exit
and the C++ destructors after it) has been seen still running 30 s later, and the launcher
then failed a complete run. A Python thread cannot guard that: a hang inside a C++ call that
holds the GIL, or in the interpreter's finalization, starves it (a ``threading.Timer`` did not
fire). So the deadline is an interval timer: at its end the kernel delivers ``SIGALRM``, whose
default action ends the process wherever it is. The launcher reads that end, after a complete
run, as the run's exit status 0 (:func:`exit_status`). Shortly before, ``faulthandler`` (a C
thread, no GIL needed) prints every thread's Python stack, so the log says where it hung.

Every node process arms it once its files are closed: the twin's nodes (``protocol.run_node``)
and the tools beside the twin (replay, the SDC consumer). A tool run on its own whose teardown
hangs ends the same way, its shell then showing 142 (128 + SIGALRM) after the stacks.

Standard library only: the launcher imports this without loading ROS.
"""

from __future__ import annotations

import faulthandler
import signal
import sys

TEARDOWN_TIMEOUT = 10.0     # s (wall) a node's process may take to exit after its run
TEARDOWN_SIGNAL = signal.SIGALRM
DUMP_AHEAD = 0.5            # s before the deadline: the stacks of a teardown still running


def arm(code: int, timeout: float = TEARDOWN_TIMEOUT) -> None:
    """This process must be gone within ``timeout`` s; ``code`` is its run's exit status.

    A complete run (``code`` 0) ends by :data:`TEARDOWN_SIGNAL`, which :func:`exit_status`
    maps back to 0; any other run ends by faulthandler's exit status 1 (still a failure).
    Arming again restarts the deadline.
    """
    try:
        faulthandler.dump_traceback_later(max(timeout - DUMP_AHEAD, timeout / 2),
                                          exit=code != 0, file=sys.stderr)
    except (AttributeError, ValueError, OSError):    # no usable stderr: the deadline holds
        pass
    if code == 0:
        signal.signal(TEARDOWN_SIGNAL, signal.SIG_DFL)
        signal.setitimer(signal.ITIMER_REAL, timeout)


def exit_status(returncode: int | None) -> int | None:
    """A node process's return code (``Popen.returncode``) as its run's exit status: ended by
    the teardown deadline of a complete run is 0; ``None`` while it runs."""
    return 0 if returncode == -TEARDOWN_SIGNAL else returncode
