"""Parts of the trial runner that decide without DDS: a stream's progress against foreign
messages, which samples of a trial the bag holds, signals during the bag's close."""
from __future__ import annotations

import os
import signal

import numpy as np
import pytest

from rrr_bringup.signals import Interrupted, exit_code_of, signals_held
from rrr_bringup.trial_streams import MAX_JUMP, REQUIRED, Recording, take
from rrr_common.samples import RESYNC, SampleGate


def _gate():
    return SampleGate("/joint_states", max_jump=MAX_JUMP)


def test_runner_takes_its_stream_and_late_samples():
    g = _gate()
    assert all(take(g, k) for k in range(100, 200))
    assert g.k_last == 199 and g.total() == 0
    assert take(g, 199) and g.k_last == 199      # a duplicate: no progress, not foreign
    assert take(g, 150) and g.k_last == 199      # behind: recorded (in window), no progress


@pytest.mark.parametrize("repeat", [1, 50])
def test_one_far_future_sample_never_moves_the_runners_view(repeat):
    g = _gate()
    for k in range(0, 10):
        take(g, k)
    for _ in range(repeat):
        assert not take(g, 1_000_000)           # the same foreign message again and again
    assert g.k_last == 9 and g.rejected["future"] == repeat
    assert take(g, 10) and g.k_last == 10
    assert not take(g, -5)                      # not a sample index at all


def test_a_genuine_jump_is_taken_once_the_stream_confirms_it():
    g = _gate()
    take(g, 5)
    far = 5 + MAX_JUMP + 100
    for i in range(RESYNC - 1):
        assert not take(g, far + i) and g.k_last == 5
    last = far + RESYNC - 1
    assert take(g, last) and g.k_last == last    # RESYNC consecutive samples: a real jump
    assert take(g, last + MAX_JUMP) and g.k_last == last + MAX_JUMP  # window: progress


def test_recording_missing_names_count_and_first_sample():
    rec = Recording(k0=1000, n=None)
    rec.set_length(50, REQUIRED)
    for s in REQUIRED:
        rec.have[s][:] = True
    assert rec.missing() == {}
    rec.have["/q_r"][20:] = False
    rec.have["/e"][49] = False
    m = rec.missing()
    assert m == {"/q_r": {"count": 30, "first_k": 1020}, "/e": {"count": 1, "first_k": 1049}}
    assert rec.k_end == 1050


def test_signal_inside_held_block_is_raised_after_it():
    old = signal.signal(signal.SIGTERM, lambda s, f: (_ for _ in ()).throw(Interrupted(s)))
    try:
        done = []
        with pytest.raises(Interrupted) as ei:
            with signals_held():
                os.kill(os.getpid(), signal.SIGTERM)
                for _ in range(1000):   # the handler runs between bytecodes: give it some
                    np.zeros(1)
                done.append(True)       # ... but the block still runs to its end
        assert done == [True]
        assert exit_code_of(ei.value) == 128 + signal.SIGTERM
    finally:
        signal.signal(signal.SIGTERM, old)


def test_a_nested_held_block_holds_until_the_outermost_ends():
    """The runner's finishing of a trial holds signals around _close, which holds them too:
    a SIGINT inside the inner block must not cut the outer one short."""
    done = []
    before = signal.getsignal(signal.SIGINT)  # default, or ignored (a background job)
    with pytest.raises(KeyboardInterrupt):
        with signals_held():
            with signals_held():
                os.kill(os.getpid(), signal.SIGINT)
                for _ in range(1000):
                    np.zeros(1)
                done.append("inner")
            done.append("outer")        # the signal was not raised at the inner exit
    assert done == ["inner", "outer"]
    assert signal.getsignal(signal.SIGINT) is before
    with signals_held() as h:           # and the next block holds again
        assert h.saved is not None


def test_a_hold_begun_early_is_ended_by_its_with_block():
    """The runner begins the hold the moment a trial's last sample is in (inside its
    recording loop) and ends it with a `with` around the trial's closing: a SIGINT in
    between (the returns, the status checks) is held, not raised there."""
    done = []
    before = signal.getsignal(signal.SIGINT)
    hold = signals_held()
    hold.__enter__()
    os.kill(os.getpid(), signal.SIGINT)
    for _ in range(1000):
        np.zeros(1)
    done.append("between")              # not cut here ...
    with pytest.raises(KeyboardInterrupt):
        with hold:                      # ... entering again keeps what it holds
            done.append("closed")
    assert done == ["between", "closed"]
    assert signal.getsignal(signal.SIGINT) is before
    with signals_held() as h:           # released: the next block holds on its own
        assert h.saved is not None


def test_exit_code_of_sigint():
    assert exit_code_of(KeyboardInterrupt()) == 130


class _Future:
    def __init__(self, answer_after: float | None, result):
        import time
        self.t = None if answer_after is None else time.monotonic() + answer_after
        self.value = result

    def done(self):
        import time
        return self.t is not None and time.monotonic() >= self.t

    def result(self):
        return self.value if self.done() else None


def _ask(monkeypatch, answers, timeout):
    """TrialRunner._ask over futures that answer (after a delay) or never (None)."""
    import time
    import types

    from rrr_bringup import trial

    monkeypatch.setattr(trial, "PARAM_RETRY_S", 0.05)
    sent = []

    def request():
        i = len(sent)
        sent.append(i)
        return _Future(answers[i] if i < len(answers) else None, f"reply {i}")

    me = types.SimpleNamespace(_check=lambda what: None)
    got = trial.TrialRunner._ask(me, request, time.monotonic() + timeout, "asking")
    return got, sent


def test_a_parameter_request_whose_reply_is_lost_is_sent_again(monkeypatch):
    got, sent = _ask(monkeypatch, [None, None, 0.0], timeout=5.0)
    assert got == "reply 2" and len(sent) == 3   # the first two replies never came


def test_a_parameter_reply_that_comes_is_taken_without_a_second_request(monkeypatch):
    got, sent = _ask(monkeypatch, [0.01], timeout=5.0)
    assert got == "reply 0" and len(sent) == 1


def test_no_reply_at_all_gives_none_at_the_deadline(monkeypatch):
    import time
    t0 = time.monotonic()
    got, sent = _ask(monkeypatch, [], timeout=0.3)
    assert got is None and 0.3 <= time.monotonic() - t0 < 2.0
    assert 2 <= len(sent) <= 7   # at most one per PARAM_RETRY_S (0.05 s) from the first
