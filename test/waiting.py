"""How the tests wait: on events (a line a process prints, a file reaching a state, a process's
exit), each bounded by an outer timeout that only a real hang reaches.

No test sleeps for a fixed time and then checks: on a busy machine any such guess is wrong one
run in a few. The outer timeouts are generous for a loaded 2-core machine and all scale with
``COPD_TWIN_TIMEOUT_FACTOR`` (default 1; set it higher on slower machines, e.g. under emulation
or valgrind, as CI setups scale their timeouts). Timing figures belong in bench/, not here.
"""
import os
import queue
import re
import subprocess
import sys
import threading
import time

import pytest


def _factor() -> float:
    raw = os.environ.get("COPD_TWIN_TIMEOUT_FACTOR", "1")
    try:
        f = float(raw)
    except ValueError:
        raise RuntimeError(f"COPD_TWIN_TIMEOUT_FACTOR={raw!r} is not a number") from None
    if not f >= 1.0:
        raise RuntimeError(f"COPD_TWIN_TIMEOUT_FACTOR={raw!r}: must be >= 1 (timeouts only "
                           f"scale up)")
    return f


TIMEOUT_FACTOR = _factor()


def scaled(seconds: float) -> float:
    """An outer timeout, scaled for this machine."""
    return seconds * TIMEOUT_FACTOR


class _Lines:
    """The lines of a process's stdout, read by a thread of their own so that a wait can time
    out even while the process prints nothing (a blocking readline cannot)."""

    def __init__(self, proc):
        self.queue, self.seen = queue.Queue(), []
        self.thread = threading.Thread(target=self._read, args=(proc.stdout,), daemon=True)
        self.thread.start()

    def _read(self, stream):
        try:
            for line in iter(stream.readline, ""):
                self.queue.put(line)
        except (ValueError, OSError):            # the test closed the pipe
            pass
        self.queue.put(None)                     # end of output


def _lines(proc) -> _Lines:
    if not hasattr(proc, "_lines"):
        proc._lines = _Lines(proc)
    return proc._lines


def wait_for_line(proc, pattern: str, timeout: float) -> list:
    """Read ``proc``'s output until a line matches the regular expression ``pattern``; return
    the lines read. Fails if the process ends first or after ``scaled(timeout)`` s."""
    src = _lines(proc)
    got = []
    deadline = time.monotonic() + scaled(timeout)
    while True:
        try:
            line = src.queue.get(timeout=max(0.0, deadline - time.monotonic()))
        except queue.Empty:
            pytest.fail(f"no line matching {pattern!r} within {scaled(timeout):g} s:\n"
                        + "".join(src.seen + got)[-3000:])
        if line is None:
            src.queue.put(None)
            pytest.fail(f"{getattr(proc, 'name', 'process')} ended (exit {proc.wait()}) with "
                        f"no line matching {pattern!r}:\n" + "".join(src.seen + got)[-3000:])
        got.append(line)
        if re.search(pattern, line):
            src.seen += got
            return got


def finish(proc, timeout: float) -> str:
    """Wait for ``proc`` to exit by itself; return all of its output (also what
    :func:`wait_for_line` read already). Killed, and the test failed, after
    ``scaled(timeout)`` s. Called in a ``finally`` while a wait of the test failed, it adds the
    output's tail to that failure's report (otherwise lost, and it says why)."""
    failing = sys.exc_info()[1]
    out = _finish(proc, timeout)
    if failing is not None:
        failing.add_note(f"--- last output of {getattr(proc, 'name', proc.args)} ---\n"
                         f"{out[-6000:]}")
    return out


def _finish(proc, timeout: float) -> str:
    try:
        if hasattr(proc, "_lines"):
            proc.wait(scaled(timeout))
        else:
            out, _ = proc.communicate(timeout=scaled(timeout))
            return out or ""
    except subprocess.TimeoutExpired:
        proc.kill()
        out = output(proc)
        pytest.fail(f"{getattr(proc, 'name', proc.args)} did not finish within "
                    f"{scaled(timeout):g} s:\n{out[-3000:]}")
    return output(proc)


def output(proc) -> str:
    """All output of an ended ``proc`` (whoever read it)."""
    if not hasattr(proc, "_lines"):
        out, _ = proc.communicate()
        return out or ""
    src = proc._lines
    proc.wait()
    src.thread.join(scaled(10))
    while True:
        try:
            line = src.queue.get_nowait()
        except queue.Empty:
            break
        if line is not None:
            src.seen.append(line)
    return "".join(src.seen)


def wait_until(predicate, timeout: float, what: str, poll: float = 0.05):
    """Poll ``predicate()`` (the state of a file, say) until it returns something true; return
    that. Fails with ``what`` after ``scaled(timeout)`` s."""
    deadline = time.monotonic() + scaled(timeout)
    while True:
        got = predicate()
        if got:
            return got
        if time.monotonic() > deadline:
            pytest.fail(f"{what}: not within {scaled(timeout):g} s")
        time.sleep(poll)
