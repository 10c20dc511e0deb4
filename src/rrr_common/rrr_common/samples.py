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
- **an announced jump.** :meth:`SampleGate.expect` (k) tells the gate where its stream
  will go on, from the graph's own protocol (the trial runner: a trial's reference and
  error streams start at its k0, thousands of samples after the previous trial's end).
  A sample in ``[k, k + max_jump]`` beyond the window is then accepted at once, the
  first one included (counted in ``resyncs``); without it the first ``resync - 1``
  samples of every later trial were rejected and the trial was incomplete.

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

:class:`SampleWindow` — the same window rule for streams whose samples must not be lost
while a jump is confirmed (ik_node's /p_r: the first samples of the next trial are a
jump; trajectory_node's /clock): the unconfirmed run is kept and, once confirmed, accepted
whole and in order (a lone far sample or a run cut short is rejected ``future`` / ``past``);
it can also resync backwards and need not anchor on the first sample. SampleGate drops
the run instead: /joint_states samples are answered as they come, so a held-back one
would be answered late. Both share :func:`_check_window`; :class:`SampleError` and
:func:`sample_index` are the reference nodes' message checks' error and k rule.

Cost: :meth:`SampleGate.admit` is a few comparisons, about 0.2 µs per sample on this
machine (``bench/run -k samples`` measures it).
"""
from __future__ import annotations

import re

__all__ = ["ACCEPT", "DUPLICATE", "FUTURE", "MAX_JUMP", "PAST", "REASONS", "REJECT", "RESYNC",
           "RESYNCED", "SampleError", "SampleGate", "SampleWindow", "UNCONFIRMED", "reason_of",
           "sample_index"]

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


def _check_window(window_name: str, window, confirm_name: str, confirm) -> None:
    """ValueError unless the window is a whole number >= 1 and the confirmation of a jump
    needs >= 2 consecutive samples (a single message must never move a stream)."""
    if int(window) != window or window < 1:
        raise ValueError(f"{window_name} must be a whole number >= 1, got {window!r}")
    if int(confirm) != confirm or confirm < 2:
        raise ValueError(f"{confirm_name} must be a whole number >= 2 (a single message must "
                         f"never move the stream), got {confirm!r}")


class SampleGate:
    """The sample stream of one topic (module docstring). ``topic``: name for the texts;
    ``k_field``: where a message carries k (``header.stamp`` or ``data[0]``)."""

    __slots__ = ("topic", "k_field", "max_jump", "resync", "k_last", "rejected", "accepted",
                 "duplicates", "resyncs", "reason", "k", "field", "problem", "k_before",
                 "_run_k", "_run_n", "_expect")

    def __init__(self, topic: str, max_jump: int = MAX_JUMP, resync: int = RESYNC,
                 k_field: str = "header.stamp"):
        _check_window("max_jump", max_jump, "resync", resync)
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
        self._expect = -1        # an announced jump's first sample (expect), -1: none

    def expect(self, k: int) -> None:
        """The stream will go on at sample ``k`` (>= 0): accept a jump into
        ``[k, k + max_jump]`` at once (the module docstring, "an announced jump")."""
        if k < 0:
            raise ValueError(f"{self.topic}: expect({k}): not a sample index")
        self._expect = int(k)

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
            if self._expect >= 0 and 0 <= k - self._expect <= self.max_jump:  # announced
                self.k_before = kl
                self.k_last = k
                self._run_n = 0
                self._expect = -1
                self.accepted += 1
                self.resyncs += 1
                return RESYNCED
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


# --- a stream whose unconfirmed run must not be lost (/p_r, /clock of the reference nodes) ---
PAST, FUTURE, DUPLICATE, UNCONFIRMED = "past", "future", "duplicate", "unconfirmed"


class SampleError(ValueError):
    """A message that is not a sample of the stream. ``reason``: a stable key (``size``,
    ``index``, ``nan``, ``flag``, or a ``SampleWindow`` verdict); ``k``: its sample index
    if readable, else None."""

    def __init__(self, reason: str, k: int | None, text: str):
        super().__init__(text)
        self.reason, self.k = reason, k


def sample_index(v) -> int | None:
    """k of a float field: an integer >= 0 (below 2**53, exactly representable), or None."""
    try:
        v = float(v)
    except (TypeError, ValueError):
        return None
    if v == v and 0.0 <= v < 9.0e15 and v == int(v):
        return int(v)
    return None


class SampleWindow:
    """Which sample indices belong to one stream that advances k by k (ROS-free).

    A well-formed sample k (see ``check_p_r``) is *offered*; ``offer`` returns the samples
    accepted now, in order, and ``rejected`` those that are not part of the stream:

    - with ``k_last`` the latest accepted sample, ``k_last < k <= k_last + window`` is
      accepted at once (the stream goes on; a reader that skipped a few samples included);
    - ``k == k_last`` is a ``duplicate`` (rejected: the same sample again changes nothing);
    - anything else (behind the stream, or more than ``window`` ahead) starts or extends a
      *candidate run*: it is accepted only once ``confirm`` consecutive samples k, k+1, ...
      have come (a genuine jump: a new trial far later, a plant restart, a reader whose
      history overflowed); then the whole run is accepted in order (``resyncs`` + 1). A run
      that an in-window sample or another run interrupts is rejected: ``future`` (ahead of
      the stream) or ``past`` (behind). So one foreign message, or the same one repeated,
      never moves the stream. There is deliberately no time limit on a run: on a loaded
      machine consecutive samples of a genuine jump can reach a starved process 0.2 s or
      more apart, and a timeout rejected valid samples (``run`` is what still waits).
    - the first sample: ``anchor_first`` True accepts it whatever its k (the stream starts
      there); False treats it as a candidate run (``unconfirmed`` if it is never confirmed).

    ``item`` is carried along (e.g. the message's values), so a run waits without loss.
    """

    def __init__(self, window: int, confirm: int = 3, anchor_first: bool = True,
                 field: str = "k"):
        _check_window("window", window, "confirm", confirm)
        self.window, self.confirm = int(window), int(confirm)
        self.anchor_first, self.field = bool(anchor_first), field
        self.k_last: int | None = None
        self.run: list = []          # [(k, item)] consecutive, outside the window
        self.resyncs = 0
        self.rejected: list = []     # [(k, item, reason, text)] since the caller's last look

    def _verdict(self, k: int) -> tuple[str, str]:
        last, f = self.k_last, self.field
        if last is None:
            return UNCONFIRMED, (f"{f} = {k} started no stream: fewer than {self.confirm} "
                                 "consecutive samples came")
        if k > last:
            return FUTURE, (f"{f} = {k} is {k - last} samples ahead of the stream (latest "
                            f"sample {last}, window {self.window}) and fewer than "
                            f"{self.confirm} consecutive samples followed it")
        return PAST, (f"{f} = {k} is behind the stream (latest sample {last}) and fewer "
                      f"than {self.confirm} consecutive samples followed it")

    def _drop_run(self) -> None:
        for k, item in self.run:
            self.rejected.append((k, item, *self._verdict(k)))
        self.run = []

    def offer(self, k: int, item=None) -> list:
        """The samples ``[(k, item), ...]`` accepted now (in order); rejected ones go to
        ``rejected`` (the class doc)."""
        last = self.k_last
        if last is None and self.anchor_first:
            self.k_last = k
            return [(k, item)]
        if last is not None and last < k <= last + self.window:
            if self.run:
                self._drop_run()
            self.k_last = k
            return [(k, item)]
        if last is not None and k == last:
            self.rejected.append((k, item, DUPLICATE,
                                  f"{self.field} = {k} is the stream's latest sample again "
                                  "(a duplicate)"))
            return []
        if self.run and k == self.run[-1][0] + 1:
            self.run.append((k, item))
        else:
            if self.run:
                self._drop_run()
            self.run = [(k, item)]
        if len(self.run) < self.confirm:
            return []
        run, self.run = self.run, []
        if last is not None:
            self.resyncs += 1
        self.k_last = run[-1][0]
        return run

    def take_rejected(self) -> list:
        """The rejections since the last call: ``[(k, item, reason, text)]``."""
        out, self.rejected = self.rejected, []
        return out
