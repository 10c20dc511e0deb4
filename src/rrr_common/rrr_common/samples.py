"""Which received messages belong to a node's sample stream (issue #8): the sample gate.

ROS-free (no rclpy import): the nodes read a message (raw CDR fast path, or a full
validation that names the field), then ask the gate before anything else happens with
it. A message the gate rejects changes no state of the node: no sample index moves, no
filter steps, nothing is answered (in lock-step the plant then times out, visibly).

:class:`SampleGate` — one per input stream (``/joint_states``, ``/homing_sensors``):

- **well-formed first.** A malformed message (a NaN or infinite value or k, a wrong
  number of values, a k that is not a sample index, wrong joint names) is rejected by
  the caller through :meth:`SampleGate.reject` with its reason (:func:`reason_of` maps a
  ``rrr_common.msgs.MessageError`` to one); it never reaches :meth:`SampleGate.admit`.
- **the window.** The first well-formed sample is accepted whatever its k (it anchors
  the stream). Afterwards a sample k is accepted if ``k_last < k <= k_last + max_jump``
  (``k_last`` = the latest accepted sample); ``k == k_last`` is a *duplicate* (accepted
  as such, e.g. the lock-step plant republishing sample 0 until its first command: the
  node answers it again without a state change); ``k < k_last`` is rejected ``past``,
  ``k > k_last + max_jump`` ``future``.
- **resync.** A genuine jump of the stream (a reader whose history overflowed while the
  node was busy; a plant that really moved on) is taken once ``resync`` consecutive
  samples k, k+1, ..., k+resync-1 arrive that are all beyond the window: the first
  ``resync - 1`` are rejected (``future``), the last is accepted (counted in
  ``resyncs``). A single foreign message, or the same one repeated, never moves the gate.
  A stream never resyncs backwards: ``past`` is always rejected (a restarted plant is
  not followed; it was not before either, the nodes ignore older samples).

Why ``max_jump`` is small (``MAX_JUMP`` = 100 samples): the plant's stream advances by
exactly one sample (lock-step and real time alike: a late real-time tick publishes every
slot it catches up); a larger step only comes from a reader that dropped samples, and
then ``resync`` consecutive samples follow at once. Within the window a foreign message
cannot be told from the plant's; the window bounds how far it can move a node.

Counters: ``rejected`` {reason: n} for every reason of :data:`REASONS`, ``accepted``,
``duplicates``, ``resyncs``. After a rejection ``reason``, ``k`` (None: unreadable),
``field`` and ``problem`` describe it, and :meth:`SampleGate.text` gives the line to log
(throttled by the caller), e.g. ``/joint_states: header.stamp (k) = 1004654 is 1000000
samples ahead of the stream (latest sample 4654, window 100); rejected``.

Cost: :meth:`SampleGate.admit` is a few comparisons, about 0.2 µs per sample on this
machine (``bench/run -k samples`` measures it).
"""
from __future__ import annotations

import re

__all__ = ["ACCEPT", "DUPLICATE", "MAX_JUMP", "REASONS", "REJECT", "RESYNC", "RESYNCED",
           "SampleGate", "reason_of"]

ACCEPT = 0      # a new sample of the stream
DUPLICATE = 1   # k == k_last: the same sample again (answer it again, change nothing)
RESYNCED = 2    # accepted: the stream jumped (resync consecutive samples beyond the window)
REJECT = 3      # not a sample of this stream: ``reason`` says why

REASONS = ("nan", "size", "index", "names", "past", "future")
"""nan: a NaN/infinite value (or k); size: wrong number of values; index: k not a sample
index (off the 1 ms grid, negative, not an integer); names: wrong JointState names;
past: k older than the latest sample; future: k beyond the window."""

MAX_JUMP = 100
"""Default window [samples]: k_last < k <= k_last + MAX_JUMP is a new sample."""
RESYNC = 3
"""Default number of consecutive samples beyond the window that confirm a jump."""


class SampleGate:
    """The sample stream of one topic (module docstring). ``topic``: name for the texts;
    ``k_field``: where a message carries k (``header.stamp`` or ``data[0]``)."""

    __slots__ = ("topic", "k_field", "max_jump", "resync", "k_last", "rejected", "accepted",
                 "duplicates", "resyncs", "reason", "k", "field", "problem", "k_before",
                 "_run_k", "_run_n")

    def __init__(self, topic: str, max_jump: int = MAX_JUMP, resync: int = RESYNC,
                 k_field: str = "header.stamp"):
        if int(max_jump) != max_jump or max_jump < 1:
            raise ValueError(f"max_jump must be a whole number >= 1, got {max_jump!r}")
        if int(resync) != resync or resync < 2:
            raise ValueError(f"resync must be a whole number >= 2 (a single message must "
                             f"never move the stream), got {resync!r}")
        self.topic = topic
        self.k_field = k_field
        self.max_jump = int(max_jump)
        self.resync = int(resync)
        self.k_last = -1
        self.rejected = dict.fromkeys(REASONS, 0)
        self.accepted = 0
        self.duplicates = 0
        self.resyncs = 0
        self.reason = ""
        self.k: int | None = None
        self.field = ""
        self.problem = ""
        self.k_before = -1       # k_last before the latest resync (for its log line)
        self._run_k = -1
        self._run_n = 0

    # --------------------------------------------------------------- the per-sample path
    def admit(self, k: int) -> int:
        """ACCEPT, DUPLICATE, RESYNCED or REJECT (``past`` / ``future`` / ``index`` for a
        negative k) for a well-formed sample with integer index k."""
        kl = self.k_last
        if k > kl:
            if k - kl <= self.max_jump or kl < 0:
                self.k_last = k
                self._run_n = 0
                self.accepted += 1
                return ACCEPT
            if self._run_n and k == self._run_k + 1:
                self._run_n += 1
            else:
                self._run_n = 1
            self._run_k = k
            if self._run_n >= self.resync:
                self.k_before = kl
                self.k_last = k
                self._run_n = 0
                self.accepted += 1
                self.resyncs += 1
                return RESYNCED
            return self._window("future", k)
        if k == kl:
            self.duplicates += 1
            return DUPLICATE
        return self._window("past" if k >= 0 else "index", k)

    def _window(self, reason: str, k: int) -> int:
        self.rejected[reason] += 1
        self.reason, self.k, self.field, self.problem = reason, k, self.k_field + " (k)", ""
        return REJECT

    def reject(self, reason: str, field: str, problem: str, k: int | None = None) -> int:
        """Count a malformed message (``reason`` one of :data:`REASONS`); REJECT. Changes
        nothing else (the window and a pending resync run stay as they were)."""
        if reason not in self.rejected:
            raise ValueError(f"unknown rejection reason {reason!r} (one of {REASONS})")
        self.rejected[reason] += 1
        self.reason, self.k, self.field, self.problem = reason, k, field, problem
        return REJECT

    def reject_error(self, ex) -> int:
        """:meth:`reject` for a validation error with ``topic``, ``field``, ``k`` and its
        text ``"<topic>: <field> <problem>"`` (``rrr_common.msgs.MessageError``)."""
        text = str(ex)
        head = f"{getattr(ex, 'topic', '')}: {ex.field} "
        problem = text[len(head):] if text.startswith(head) else text
        return self.reject(reason_of(ex.field, text), ex.field, problem, ex.k)

    # ----------------------------------------------------------------------- reporting
    def text(self) -> str:
        """The latest rejection (or resync) as one line naming topic, field and k."""
        r, k, kl = self.reason, self.k, self.k_last
        if r == "future":
            return (f"{self.topic}: {self.field} = {k} is {k - kl} samples ahead of the stream "
                    f"(latest sample {kl}, window {self.max_jump}; a jump is taken after "
                    f"{self.resync} consecutive samples); rejected")
        if r == "past":
            return (f"{self.topic}: {self.field} = {k} is behind the stream (latest sample "
                    f"{kl}); rejected")
        if r == "index" and not self.problem:
            return f"{self.topic}: {self.field} = {k} is not a sample index; rejected"
        at = f" (sample {k})" if k is not None else ""
        return f"{self.topic}: {self.field} {self.problem}{at}; rejected"

    def resync_text(self) -> str:
        return (f"{self.topic}: the stream jumped from sample {self.k_before} to {self.k_last} "
                f"({self.resync} consecutive samples beyond the window of {self.max_jump}); "
                "following it")

    def counts(self) -> dict:
        """{reason: n} of every reason (a copy)."""
        return dict(self.rejected)

    def total(self) -> int:
        return sum(self.rejected.values())

    def summary(self) -> dict:
        return {"k": self.k_last, "accepted": self.accepted, "duplicates": self.duplicates,
                "resyncs": self.resyncs}


def reason_of(field: str, message: str) -> str:
    """The :data:`REASONS` entry of a validation error (``rrr_common.msgs.MessageError``:
    its ``field`` and its text): a NaN/inf value or k -> ``nan``; JointState names ->
    ``names``; a count of values -> ``size``; anything else about the stamp or k (off the
    grid, negative, not an integer, unreadable) -> ``index``."""
    f, m = field or "", message or ""
    if " is NaN" in m or " is infinite" in m or re.search(r"= [+-]?(nan|inf)\b", m):
        return "nan"
    if f == "name":
        return "names"
    if re.search(r"\bhas \d+ values", m):
        return "size"
    return "index"
