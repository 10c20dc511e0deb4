"""Parts of the trial runner that decide without DDS: a stream's progress against foreign
messages, which samples of a trial the bag holds, signals during the bag's close."""
from __future__ import annotations

import os
import signal

import numpy as np
import pytest

from rrr_bringup.trial import (MAX_JUMP, REQUIRED, Interrupted, _KGate, _Recording,
                               exit_code_of, signals_held)


def test_gate_follows_its_stream():
    g = _KGate()
    for k in range(100, 200):
        assert g.take(k)
    assert g.k == 199 and not g.reject
    assert g.take(199) and g.k == 199          # a duplicate: no progress, not foreign
    assert g.take(150) and g.k == 199          # behind: recorded (in window), no progress
    assert g.reject["behind"] == 1


@pytest.mark.parametrize("repeat", [1, 50])
def test_one_far_future_sample_never_moves_the_stream(repeat):
    g = _KGate()
    for k in range(0, 10):
        g.take(k)
    for _ in range(repeat):
        assert not g.take(1_000_000)             # the same foreign message again and again
    assert g.k == 9 and g.reject["future"] == repeat
    assert g.take(10) and g.k == 10


def test_a_genuine_jump_is_taken_once_the_stream_confirms_it():
    g = _KGate()
    g.take(5)
    far = 5 + MAX_JUMP + 100
    assert not g.take(far) and not g.take(far + 1)
    assert g.take(far + 2) and g.k == far + 2   # three consecutive samples: a real jump
    assert g.take(far + 3) and g.k == far + 3


def test_jump_within_the_window_is_progress():
    g = _KGate()
    g.take(0)
    assert g.take(MAX_JUMP) and g.k == MAX_JUMP


def test_recording_missing_names_count_and_first_sample():
    rec = _Recording(k0=1000, n=None)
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


def test_exit_code_of_sigint():
    assert exit_code_of(KeyboardInterrupt()) == 130
