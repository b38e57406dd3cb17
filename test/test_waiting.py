"""The tests' waiting helpers: a failed wait says what the process it waited on printed."""
import subprocess
import sys

import pytest

from waiting import finish, wait_until


def test_a_failed_wait_reports_the_last_output_of_the_process_it_waited_on():
    proc = subprocess.Popen([sys.executable, '-c', 'print("the last words")'],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    with pytest.raises(pytest.fail.Exception) as failed:
        try:
            wait_until(lambda: None, 0.05, 'a state never reached')
        finally:
            assert 'the last words' in finish(proc, 30)
    assert 'a state never reached' in str(failed.value)
    assert any('the last words' in note for note in failed.value.__notes__)


def test_a_wait_that_succeeded_adds_nothing():
    proc = subprocess.Popen([sys.executable, '-c', 'print("fine")'], stdout=subprocess.PIPE,
                            text=True)
    try:
        assert wait_until(lambda: 1, 5, 'at once') == 1
    finally:
        assert finish(proc, 30).strip() == 'fine'
