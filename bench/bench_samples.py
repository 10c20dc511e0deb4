"""Benchmark of the sample gate (rrr_common.samples.SampleGate) on the per-sample path of
controller_node and homing_node: the cost of admitting a sample of the stream and of
rejecting a foreign one (issue #8); and of unpacking and checking one /tau command, the
plant's per-sample input (was a timed test, which failed on a loaded machine)."""
from __future__ import annotations

import timeit

from bench import Row
from rrr_common.msgs import CommandPacker, unpack_command
from rrr_common.samples import SampleGate


def rows() -> list[Row]:
    n = 20_000
    ks = list(range(n))
    g = SampleGate("/joint_states")
    best = min(timeit.repeat(lambda: [g.admit(k) for k in ks], number=1, repeat=5)) / n
    g2 = SampleGate("/joint_states")
    g2.admit(0)
    bad = min(timeit.repeat(lambda: [g2.admit(10**6) for _ in ks], number=1, repeat=5)) / n
    m = CommandPacker().pack(5, [1.0, 2.0, 3.0])
    unpack = min(timeit.repeat(lambda: unpack_command(m), number=n, repeat=5)) / n
    return [
        Row("SampleGate.admit, accepted sample", best * 1e6, "µs/sample", "<= 3",
            f"best of 5 runs of {n} samples"),
        Row("SampleGate.admit, rejected (far future)", bad * 1e6, "µs/sample", "<= 3",
            f"best of 5 runs of {n} samples"),
        Row("unpack_command, one /tau command", unpack * 1e6, "µs/message", "<= 20",
            f"best of 5 runs of {n} messages"),
    ]
