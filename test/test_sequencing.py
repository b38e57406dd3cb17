"""The window discipline of a block node (copd_twin.nodes.sequencing), without ROS: order,
duplicates, the clock gate of a leading block, the end of the run, re-sending, and what a
failing kernel leaves behind."""
import numpy as np
import pytest

from copd_twin.nodes.sequencing import CACHE, IndexTrack, KernelError, Rejected, WindowSequence

W = 1_000_000_000          # ns, a 1 s window


class Counter:
    """A block whose state counts the windows and sums its input; it can be told to fail."""
    name = "counter"

    def __init__(self, fail_at=None, error=RuntimeError):
        self.fail_at, self.error = fail_at, error

    def advance(self, k, state, u):
        if self.error is ValueError and k == self.fail_at:
            raise ValueError("input refused")          # a block's input check: nothing changed
        state["x"] += u["a"]                           # advanced in place ...
        if k == self.fail_at:
            raise self.error("the solver diverged\nat step 417")   # ... then a failure
        return {"y": state["x"].copy()}, np.zeros((1, 2))


def sequence(leading=False, **kw):
    seq = WindowSequence(Counter(**kw), {"x": np.zeros(2)}, W, leading)
    seq.start(3)
    return seq


def feed(seq, k, value=1.0):
    seq.receive(k, lambda: {"a": np.full(2, value)})


def test_windows_advance_in_order_and_the_end_is_not_advanced():
    seq = sequence()
    assert seq.advance() is None and seq.waiting()          # nothing held yet
    for k in range(3):
        feed(seq, k, value=k + 1.0)
        done = seq.advance()
        assert (done.k, done.out_index, seq.k) == (k, k, k + 1)
    np.testing.assert_array_equal(done.outputs["y"], [6.0, 6.0])
    feed(seq, 3)                                             # after the end: dropped
    assert seq.advance() is None and seq.pending is None and not seq.waiting()


def test_duplicates_and_windows_ahead_are_rejected_and_the_held_input_kept():
    seq = sequence()
    feed(seq, 0, value=5.0)
    with pytest.raises(Rejected) as e:
        feed(seq, 0)
    assert e.value.reason == "duplicate"
    with pytest.raises(Rejected) as e:
        feed(seq, 2)
    assert e.value.reason == "out_of_order"
    assert seq.advance().outputs["y"][0] == 5.0              # the first window 0 was kept
    with pytest.raises(Rejected) as e:
        feed(seq, 0)                                         # already advanced
    assert e.value.reason == "duplicate"


def test_a_leading_block_waits_for_the_clock_and_its_output_is_one_ahead():
    seq = sequence(leading=True)
    feed(seq, 0)
    assert not seq.ready()                                   # no /clock yet, not even t_0 = 0
    seq.clock(0)
    seq.advance()
    feed(seq, 1)
    assert not seq.ready() and seq.waiting()
    assert seq.need("in", "/clock") == {"/clock": W}         # the input is here, not the clock
    assert seq.clock(W) and not seq.clock(W)                 # progress once
    done = seq.advance()
    assert (done.k, done.out_index) == (1, 2)
    assert seq.need("in", "/clock") == {"in": 2, "/clock": 2 * W}


def test_a_block_that_refuses_its_input_rejects_the_window():
    seq = sequence(fail_at=1, error=ValueError)
    feed(seq, 0)
    seq.advance()
    feed(seq, 1)
    with pytest.raises(Rejected) as e:
        seq.advance()
    assert e.value.reason == "rejected_by_block" and "input refused" in str(e.value)
    assert seq.k == 1 and seq.pending is None
    np.testing.assert_array_equal(seq.state["x"], [1.0, 1.0])   # unchanged


def test_a_failing_kernel_leaves_the_sequence_as_before_the_window():
    seq = sequence(fail_at=1)
    feed(seq, 0)
    seq.advance()
    before = {"x": seq.state["x"].copy()}                    # what the checkpoint holds
    feed(seq, 1, value=10.0)
    with pytest.raises(KernelError) as e:
        seq.advance(restore=lambda: {k: v.copy() for k, v in before.items()})
    text = str(e.value)
    assert "\n" not in text                                  # one line
    assert text.startswith("counter window 1: RuntimeError: the solver diverged")
    assert "input kept, state restored" in text
    assert seq.k == 1 and seq.pending is not None            # the window can be advanced again
    np.testing.assert_array_equal(seq.state["x"], [1.0, 1.0])
    seq.block.fail_at = None                                 # e.g. after a restart
    assert seq.advance().outputs["y"][0] == 11.0


def test_without_a_checkpoint_the_failure_says_the_state_was_not_restored():
    seq = sequence(fail_at=0, error=FloatingPointError)
    feed(seq, 0)
    with pytest.raises(KernelError, match="FloatingPointError.*state not restored"):
        seq.advance()
    assert seq.pending is not None and seq.k == 0


def test_a_checkpoint_that_cannot_be_read_still_gives_the_kernels_error():
    seq = sequence(fail_at=0)
    feed(seq, 0)

    def unreadable():
        raise OSError("no such checkpoint")
    with pytest.raises(KernelError, match="RuntimeError.*state not restored .OSError: no such"):
        seq.advance(restore=unreadable)
    assert seq.pending is not None and seq.k == 0


def test_the_last_outputs_are_kept_for_re_sending():
    seq = sequence()
    for i in range(CACHE + 3):
        seq.remember(i, f"msg {i}")
    assert seq.cached(2) is None and seq.cached(3) == "msg 3"
    assert seq.cached(CACHE + 2) == f"msg {CACHE + 2}" and len(seq.cache) == CACHE
    assert seq.cached_between(0, 4) == ["msg 3", "msg 4"]        # what is still kept


def test_a_reader_tracks_its_gaps_and_takes_a_late_window_once():
    t = IndexTrack()
    assert all(t.add(k) for k in (5, 6, 9, 10))    # a reader started at window 5
    assert t.gap() == (7, 8) and t.asking(give_up=3) == (7, 8) and t.asked == 1
    assert not t.add(6) and not t.add(10)           # duplicates
    assert t.add(8) and t.gap() == (7, 7)           # a run filled in any order
    assert t.add(7) and t.gap() is None and t.low == 11 and t.asked == 0
    assert not t.add(7) and not t.add(4)            # before the first one seen: not asked for
    assert t.gap(upto=12) == (11, 12) and t.gap(upto=10) is None   # a run that ends
    assert t.has_through(10) and not t.has_through(11)


def test_a_gap_asked_for_in_vain_is_given_up_and_the_rest_goes_on():
    t = IndexTrack()
    for k in (0, 1, 3, 5):
        t.add(k)
    assert [t.asking(give_up=2) for _ in range(2)] == [(2, 2), (2, 2)]
    assert t.asking(give_up=2) == (4, 4) and t.given_up == [2]    # 2 skipped, 4 asked next
    assert t.asking(give_up=2) == (4, 4) and t.asking(give_up=2) is None
    assert t.given_up == [2, 4] and t.low == 6 and t.has_through(5)


def test_a_reader_there_at_the_start_asks_for_the_first_windows_it_missed():
    t = IndexTrack()
    t.expect_from(0)                                 # it saw the run start
    assert t.add(2) and t.add(3) and t.gap() == (0, 1)
    late = IndexTrack()
    assert late.add(2) and late.add(3) and late.add(5)   # window 0 and 1 came before the clock
    late.expect_from(0)
    assert late.gap() == (0, 1) and late.add(0) and late.add(1) and late.gap() == (4, 4)
    assert late.low == 4 and not late.add(3)
    assert late.add(4) and late.low == 6 and late.has_through(5)
