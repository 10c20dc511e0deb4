"""Trial analysis (docs/method.md §6.6): error statistics, tables and plots. ROS-free.

Works on arrays (:func:`summarize`) or on a trial bag read with ``rosbags``
(:func:`load_bag` -> :class:`TrialData`). Definitions:

- joint error e = q_r − q per joint, as the controller published it on /e [rad];
- tip error = FK(q_r) − FK(q) in x, y, z [m] with ``rrr_kinematics.forward``, where
  q = q_r − e (exactly the joint angles the controller's e refers to);
- true tip error = FK(q_r) − tip_true, if the plant published /sim/tip_true (includes the
  link deflection the joint encoders cannot see);
- RMS = sqrt(mean(x²)) and max = max |x| over the recorded samples of the trial, per
  component; missing samples (an aborted trial) are left out, not zero-filled;
- saturation: samples in which the commanded /tau exceeded a motor limit (any joint), and
  per joint.

Bad rows in the bag (issue #8). A bag holds what was published, garbage included; the
analysis uses the rows it can trust and reports every other one, it never fails on them:

- Event rows (/trial, /schedule, /homing/state) must have their size and valid fields
  (indices integers 0 <= x < 9e15, the ``rrr_common.msgs`` rule; owner 0/1/2, feedback
  0/1/2 (``FEEDBACK_NAMES``); /homing/state offsets finite or NaN); /plant/status and /trial/status must be
  JSON. Other rows are skipped and counted in ``rejected[topic]`` by reason
  (``undecodable``, ``wrong_type``, ``wrong_size``, ``nonfinite``, ``out_of_range``,
  ``not_json``), with the first case named (message index in the bag, field, value).
  The window k0, n is the last *valid* /trial (or the caller's k0, n).
- Sample rows of the 1 kHz streams are rejected (same report) for ``wrong_size`` (e.g. a
  JointState with 2 positions, a /tau with 2 values), ``bad_k`` (data[0] not a sample
  index: NaN, inf, negative, not an integer; a JointState stamp off the 1 ms grid),
  ``nonfinite_value`` (NaN/inf in a field that must be finite; /homing_sensors z_latch
  may be NaN) and ``outside_window`` (k not in k0 … k0+n−1).
- Duplicates: several valid rows with the same k on one stream. The bag has no publisher
  id (rclpy Jazzy's message_info holds source/received timestamps and sequence numbers,
  no publisher GID, so the runner cannot record one), and arrival order proves nothing:
  an injected /tau may come before or after the controller's row for the same k (in
  lock-step the plant even applies the first valid one it gets). So: identical rows
  (the controller answering a republished sample again) are one sample, counted in
  ``duplicates[topic]["identical"]``; rows that differ make the sample *ambiguous*: it
  is left out of that stream (NaN, not held), counted in ``"conflicting"`` with its k
  (``conflicting_k``, first 20). A duplicate is never averaged, and neither row replaces
  the other; a trial with an ambiguous sample of a required stream is not complete.
- Completeness (:func:`completeness`, also in every summary): per stream, how many
  samples of the window it holds (valid, finite, unambiguous), how many are missing and
  the first missing k; ``complete`` is true only if every required stream (/joint_states,
  /tau, /q_r, /e) holds every sample of the window.
- Ownership: the valid /schedule entries of the bag give the owner of each window
  sample (the entry with the largest k_from <= k, ties: the later one), reported as
  ``ownership`` (samples per owner, first sample not owned by the controller).

Metadata: :func:`analyse_folder` stores the caller's (the runner's) fields in
``meta.json`` beside the bag before analysing; a re-analysis (``python -m
rrr_bringup.analysis <folder>``) reads them back, so summary.json keeps every field
(trial folders from before meta.json: the fields of the old summary.json that the
analysis does not compute).
"""
from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rrr_bringup.recorder import joint_state_fields
from rrr_common.cdr import f64_array_offset
from rrr_common.protocol import FEEDBACK_NAMES, NS_PER_SAMPLE, OWNER_NAMES, Ts

_NAN3 = (math.nan,) * 3

JOINT_FIELDS = ("e1", "e2", "e3")
AXES = ("x", "y", "z")
K_LIMIT = 9.0e15
"""A sample index is an integer 0 <= k < K_LIMIT (exact in float64; rrr_common.msgs)."""


def _j(prefix: str) -> tuple[str, ...]:
    return tuple(f"{prefix}{i}" for i in (1, 2, 3))


# data layouts of the recorded arrays (rrr_common.topics, not imported: that needs ROS)
FIELDS = {
    "/e": ("k", *_j("e")),
    "/q_r": ("k", *_j("q"), *_j("qd"), *_j("qdd")),
    "/p_r": ("k", "x", "y", "z", "xd", "yd", "zd", "xdd", "ydd", "zdd", "ik"),
    "/tau": ("k", *_j("tau")),
    "/controller/state": ("k", *_j("q_hat"), *_j("qd_hat"), *_j("v"), *_j("u_ilc")),
    "/homing_sensors": ("k", *_j("sensor"), *_j("z_pulse"), *_j("z_latch")),
    "/sim/tip_true": ("k", "x", "y", "z"),
}
NAN_OK = {"/homing_sensors": _j("z_latch")}  # NaN before the first Z-pulse
# base topic names (without the namespace) and the columns kept from each
STREAMS = {
    "/e": ("e", 3),
    "/q_r": ("q_r9", 9),
    "/p_r": ("p_r10", 10),
    "/tau": ("tau_cmd", 3),
    "/controller/state": ("ctrl12", 12),
    "/homing_sensors": ("homing9", 9),
    "/sim/tip_true": ("tip_true", 3),
}
JOINT_STREAMS = {"/joint_states": "js", "/sim/joint_states_true": "js_true"}
EVENTS = ("/trial", "/schedule", "/homing/state", "/plant/status", "/trial/status")
EVENT_FIELDS = {"/trial": ("trial_id", "k0", "n", "feedback"),
                "/schedule": ("k_from", "owner"),
                "/homing/state": ("k", "phase", *_j("offset"))}
REQUIRED = ("/joint_states", "/tau", "/q_r", "/e")
"""Streams a complete trial holds every sample of."""
F64, JOINT_STATE, STRING = ("std_msgs/msg/Float64MultiArray", "sensor_msgs/msg/JointState",
                            "std_msgs/msg/String")
META_FILE = "meta.json"
LIST_MAX = 20  # sample indices listed per stream (missing, conflicting)


def rms(x, axis=0) -> np.ndarray:
    """Root mean square over ``axis``, ignoring NaN (missing samples)."""
    x = np.asarray(x, dtype=float)
    return np.sqrt(np.nanmean(x * x, axis=axis))


def max_abs(x, axis=0) -> np.ndarray:
    """max |x| over ``axis``, ignoring NaN."""
    return np.nanmax(np.abs(np.asarray(x, dtype=float)), axis=axis)


def tip_error(q_r, q) -> np.ndarray:
    """FK(q_r) − FK(q), (N, 3) [m] (docs/method.md §2.3 via rrr_kinematics.forward)."""
    from rrr_kinematics.kinematics import forward

    q_r = np.asarray(q_r, dtype=float)
    q = np.asarray(q, dtype=float)
    out = np.full(q_r.shape, np.nan)
    ok = np.isfinite(q_r).all(axis=1) & np.isfinite(q).all(axis=1)
    if ok.any():
        out[ok] = forward(q_r[ok]) - forward(q[ok])
    return out


def _stats(x) -> dict:
    x = np.asarray(x, dtype=float)
    good = np.isfinite(x).all(axis=1)
    if not good.any():
        return {"rms": [math.nan] * x.shape[1], "max": [math.nan] * x.shape[1],
                "rms_norm": math.nan, "max_norm": math.nan}
    x = x[good]
    norm = np.linalg.norm(x, axis=1)
    return {"rms": rms(x).tolist(), "max": max_abs(x).tolist(),
            "rms_norm": float(rms(norm)), "max_norm": float(norm.max())}


def summarize(e, q_r, tip_true=None, tau_cmd=None, tau_max=None) -> dict:
    """Statistics of one trial from arrays (N, 3): joint and tip errors, saturation.

    ``e``: /e errors; ``q_r``: joint references of the same samples; ``tip_true``:
    measured true tip (optional); ``tau_cmd`` with ``tau_max`` (3,): saturation counts.
    """
    e = np.asarray(e, dtype=float).reshape(-1, 3)
    q_r = np.asarray(q_r, dtype=float).reshape(-1, 3)
    if e.shape != q_r.shape:
        raise ValueError(f"e has shape {e.shape}, q_r {q_r.shape}: expected the same (N, 3)")
    good = np.isfinite(e).all(axis=1)
    out = {"samples": int(good.sum()), "joint_error": _stats(e)}
    tip = tip_error(q_r, q_r - e)
    out["tip_error"] = _stats(tip)
    if tip_true is not None:
        tip_true = np.asarray(tip_true, dtype=float).reshape(-1, 3)
        from rrr_kinematics.kinematics import forward

        ok = np.isfinite(q_r).all(axis=1) & np.isfinite(tip_true).all(axis=1)
        err = np.full(q_r.shape, np.nan)
        if ok.any():
            err[ok] = forward(q_r[ok]) - tip_true[ok]
        out["tip_error_true"] = _stats(err)
    else:
        out["tip_error_true"] = None
    if tau_cmd is not None and tau_max is not None:
        tau_cmd = np.asarray(tau_cmd, dtype=float).reshape(-1, 3)
        over = np.abs(tau_cmd) > np.asarray(tau_max, dtype=float)
        out["saturation"] = {"samples": int(over.any(axis=1).sum()),
                             "per_joint": over.sum(axis=0).astype(int).tolist()}
    else:
        out["saturation"] = None
    return out


# --- reading a trial bag -----------------------------------------------------------------
@dataclass
class TrialData:
    """A trial's recorded arrays, row i = sample k0 + i (NaN where nothing was recorded)."""

    k0: int
    n: int
    arrays: dict = field(default_factory=dict)
    events: dict = field(default_factory=dict)      # base topic -> [(k, value)] (valid rows)
    counts: dict = field(default_factory=dict)      # base topic -> messages in the bag
    namespace: str = ""

    @property
    def t(self) -> np.ndarray:
        return np.arange(self.n) * Ts

    def get(self, name: str):
        return self.arrays.get(name)

    @property
    def e(self):
        return self.arrays.get("e")

    @property
    def q_r(self):
        a = self.arrays.get("q_r9")
        return None if a is None else a[:, 0:3]

    @property
    def p_r(self):
        a = self.arrays.get("p_r10")
        return None if a is None else a[:, 0:3]

    @property
    def tau_cmd(self):
        return self.arrays.get("tau_cmd")

    @property
    def tip_true(self):
        return self.arrays.get("tip_true")

    seen: dict = field(default_factory=dict)        # base topic -> (n,) bool: sample held
    rejected: dict = field(default_factory=dict)    # base topic -> {count, reasons}
    duplicates: dict = field(default_factory=dict)  # base topic -> {rows, identical, ...}

    def recorded(self, base: str) -> int:
        """Samples of ``base`` (e.g. "/e") the window holds: valid, finite, unambiguous."""
        s = self.seen.get(base)
        return 0 if s is None else int(s.sum())

    def missing(self, base: str) -> list[int]:
        """Sample indices k of the window that ``base`` lacks (all of them if absent)."""
        s = self.seen.get(base)
        if s is None:
            return list(range(self.k0, self.k0 + self.n))
        return (np.flatnonzero(~s) + self.k0).tolist()

    def ownership(self) -> dict | None:
        """Window samples per owner from the valid /schedule entries (None: no entry)."""
        return ownership(self.events.get("/schedule", []), self.k0, self.n)


class _Rejects:
    """Rejected rows per base topic: count, and per reason the count and the first case."""

    def __init__(self):
        self.by_topic: dict[str, dict] = {}

    def add(self, topic: str, reason: str, text: str, count: int = 1) -> None:
        if count <= 0:
            return
        t = self.by_topic.setdefault(topic, {"count": 0, "reasons": {}})
        t["count"] += count
        r = t["reasons"].setdefault(reason, {"count": 0, "first": text})
        r["count"] += count


def _namespace(topics) -> str:
    for t in topics:
        if t.endswith("/joint_states") and not t.endswith("/sim/joint_states_true"):
            return t[: -len("/joint_states")]
    for t in topics:
        if t.endswith("/e"):
            return t[:-2]
    return ""


def _is_index(v) -> bool:
    """v (a float) is a sample index: an integer 0 <= v < K_LIMIT."""
    return v == v and 0.0 <= v < K_LIMIT and v == math.floor(v)


def _where(base: str, j: int, t: int) -> str:
    return f"{base}: message {j} (bag time sample {t // NS_PER_SAMPLE})"


def _f64(buf) -> np.ndarray:
    """data of a CDR Float64MultiArray, read straight from the bytes (rrr_common.cdr;
    raises if malformed)."""
    e, pos, cnt = f64_array_offset(buf)
    return np.frombuffer(buf, dtype=e + "f8", count=cnt, offset=pos)


def _values_text(v) -> str:
    return "NaN" if v != v else repr(float(v))


def _event_problem(base: str, d: np.ndarray) -> tuple[str, str] | None:
    """(reason, text) if the event row ``d`` of ``base`` is not valid, else None."""
    fields = EVENT_FIELDS[base]
    if d.size != len(fields):
        return "wrong_size", (f"data has {d.size} values, expected {len(fields)} = "
                              f"[{', '.join(fields)}]")
    for i, (name, v) in enumerate(zip(fields, d.tolist())):
        what = f"data[{i}] ({name}) = {_values_text(v)}"
        if name.startswith("offset"):
            if math.isinf(v):
                return "nonfinite", f"{what}: an offset is finite or NaN (before done)"
            continue
        if not math.isfinite(v):
            return "nonfinite", f"{what} is not finite"
        if name == "owner" and v not in OWNER_NAMES:
            return "out_of_range", f"{what} is not one of {sorted(OWNER_NAMES)} {OWNER_NAMES}"
        if name == "feedback" and v not in FEEDBACK_NAMES:
            return "out_of_range", (f"{what} is not one of {sorted(FEEDBACK_NAMES)} "
                                    f"{FEEDBACK_NAMES}")
        if not _is_index(v):
            return "out_of_range", f"{what} is not an integer >= 0 (below {K_LIMIT:g})"
    return None


def _read_events(base, msgs, rej: _Rejects, ts) -> list:
    out = []
    for j, (t, msgtype, buf) in enumerate(msgs):
        where = _where(base, j, t)
        if base in EVENT_FIELDS:
            if msgtype != F64:
                rej.add(base, "wrong_type", f"{where}: type {msgtype}, expected {F64}")
                continue
            try:
                d = _f64(buf).copy()
            except Exception as ex:  # malformed CDR: several exception types
                rej.add(base, "undecodable", f"{where}: not a Float64MultiArray ({ex})")
                continue
            bad = _event_problem(base, d)
            if bad is not None:
                rej.add(base, bad[0], f"{where}: {bad[1]}")
                continue
            out.append((int(d[0]), d))
        else:  # JSON status
            if msgtype != STRING:
                rej.add(base, "wrong_type", f"{where}: type {msgtype}, expected {STRING}")
                continue
            try:
                text = ts.deserialize_cdr(buf, STRING).data
            except Exception as ex:
                rej.add(base, "undecodable", f"{where}: not a String ({ex})")
                continue
            try:
                val = json.loads(text)
            except ValueError as ex:
                rej.add(base, "not_json", f"{where}: not JSON ({ex}): {text[:60]!r}")
                continue
            if not isinstance(val, dict):
                val = {"value": val}
            k = val.get("k")
            ok = isinstance(k, (int, float)) and not isinstance(k, bool) and _is_index(float(k))
            out.append((int(k) if ok else None, val))
    return out


def _parse_f64_stream(base, msgs, width, rej: _Rejects):
    """(k (m,), values (m, width), message index (m,)) of the rows of the right size."""
    fields = FIELDS.get(base, ("k",) + tuple(f"v{i}" for i in range(1, width + 1)))
    rows, idx = [], []
    for j, (t, msgtype, buf) in enumerate(msgs):
        if msgtype != F64:
            rej.add(base, "wrong_type", f"{_where(base, j, t)}: type {msgtype}, expected {F64}")
            continue
        try:
            d = _f64(buf)
        except Exception as ex:  # malformed CDR
            rej.add(base, "undecodable", f"{_where(base, j, t)}: not a Float64MultiArray ({ex})")
            continue
        if d.size != width + 1:
            kt = f"data[0] (k) = {_values_text(d[0])}" if d.size else "no data"
            rej.add(base, "wrong_size", f"{_where(base, j, t)}, {kt}: data has {d.size} values, "
                                        f"expected {width + 1} = [{', '.join(fields)}]")
            continue
        rows.append(d)
        idx.append(j)
    if not rows:
        return np.empty(0), np.empty((0, width)), np.empty(0, dtype=int)
    a = np.vstack(rows)
    return a[:, 0], a[:, 1:], np.asarray(idx)


def _parse_joint_stream(base, msgs, rej: _Rejects, ts):
    """(k, values (m, 9) = position, velocity, effort, message index) of the valid rows
    (an empty velocity or effort array is NaN; other sizes or non-finite values reject)."""
    ks, rows, idx, empty = [], [], [], {}
    names = ("position", "velocity", "effort")
    for j, (t, msgtype, buf) in enumerate(msgs):
        where = _where(base, j, t)
        if msgtype != JOINT_STATE:
            rej.add(base, "wrong_type", f"{where}: type {msgtype}, expected {JOINT_STATE}")
            continue
        try:
            sec, nsec, p, v, f = joint_state_fields(buf)
        except Exception:  # not the common layout: the typestore decides
            try:
                m = ts.deserialize_cdr(buf, JOINT_STATE)
            except Exception as ex:
                rej.add(base, "undecodable", f"{where}: not a JointState ({ex})")
                continue
            sec, nsec = int(m.header.stamp.sec), int(m.header.stamp.nanosec)
            p, v, f = (tuple(np.asarray(getattr(m, a), dtype=float).tolist()) for a in names)
        if sec < 0 or not 0 <= nsec < 1_000_000_000 or nsec % NS_PER_SAMPLE:
            rej.add(base, "bad_k", f"{where}: header.stamp = {sec}.{nsec:09d} s is not a "
                                   "sample time (on the Ts = 1 ms grid, >= 0)")
            continue
        k = sec * 1000 + nsec // NS_PER_SAMPLE
        if not (len(p) == 3 and len(v) == 3 and len(f) == 3):
            wrong = next((a for a, x in zip(names, (p, v, f))
                          if len(x) != 3 and (len(x) or a == "position")), None)
            if wrong is not None:
                x = {"position": p, "velocity": v, "effort": f}[wrong]
                rej.add(base, "wrong_size", f"{where}, sample k {k}: {wrong} has {len(x)} "
                                            "values, expected 3 (joint1..3)")
                continue
            empty[len(rows)] = np.repeat([len(p) == 0, len(v) == 0, len(f) == 0], 3)
            v, f = v or _NAN3, f or _NAN3
        ks.append(k)
        rows.append(p + v + f)
        idx.append(j)
    if not rows:
        return np.empty(0), np.empty((0, 9)), np.empty(0, dtype=int)
    a, ks, idx = np.array(rows, dtype=float), np.asarray(ks, dtype=float), np.asarray(idx)
    bad = ~np.isfinite(a)
    for i, mask in empty.items():   # an empty velocity / effort is NaN by design
        bad[i] &= ~mask
    rows_bad = np.flatnonzero(bad.any(axis=1))
    if rows_bad.size:
        i = rows_bad[0]
        c = int(np.flatnonzero(bad[i])[0])
        t = msgs[idx[i]][0]
        rej.add(base, "nonfinite_value", f"{_where(base, int(idx[i]), t)}, sample k "
                                         f"{int(ks[i])}: {names[c // 3]}[{c % 3}] = "
                                         f"{_values_text(a[i, c])}", count=rows_bad.size)
        keep = ~bad.any(axis=1)
        a, ks, idx = a[keep], ks[keep], idx[keep]
    return ks, a, idx


def _valid_k(k: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore"):
        return np.isfinite(k) & (k >= 0) & (k < K_LIMIT) & (k == np.floor(k))


def _select(base, k, v, j, k0, n, rej: _Rejects, check_values=True, times=None):
    """The window of one stream: (values (n, width) NaN where not held, held (n,),
    duplicates report or None). Rejects bad k, non-finite values, rows outside the
    window; identical duplicates are one sample, differing ones leave it out.
    ``j``: message index of each row, ``times``: bag time of each message (for the texts)."""

    def where(b):
        jj = int(j[b])
        return _where(base, jj, times[jj]) if times is not None else f"{base}: message {jj}"

    fields = FIELDS.get(base, ("k",) + tuple(f"v{i}" for i in range(1, v.shape[1] + 1)))
    width = v.shape[1]
    out = np.full((n, width), np.nan)
    held = np.zeros(n, dtype=bool)
    if k.size == 0:
        return out, held, None
    okk = _valid_k(k)
    bad = np.flatnonzero(~okk)
    if bad.size:
        b = bad[0]
        rej.add(base, "bad_k", f"{where(b)}: data[0] (k) = {_values_text(k[b])} is not a "
                               "sample index (an integer >= 0)", count=bad.size)
    if check_values:
        fin = np.isfinite(v)
        nan_ok = [fields.index(f) - 1 for f in NAN_OK.get(base, ())]
        if nan_ok:
            fin[:, nan_ok] |= np.isnan(v[:, nan_ok])
        badv = np.flatnonzero(okk & ~fin.all(axis=1))
        if badv.size:
            b = badv[0]
            c = int(np.flatnonzero(~fin[b])[0])
            rej.add(base, "nonfinite_value", f"{where(b)}, sample k {int(k[b])}: "
                                             f"data[{c + 1}] ({fields[c + 1]}) = "
                                             f"{_values_text(v[b, c])}", count=badv.size)
            okk = okk & fin.all(axis=1)
    i = np.where(okk, k, -1.0) - k0
    inw = okk & (i >= 0) & (i < n)
    outside = np.flatnonzero(okk & ~inw)
    if outside.size:
        b = outside[0]
        rej.add(base, "outside_window", f"{where(b)}: sample k {int(k[b])} is "
                                        f"outside the trial window {k0}..{k0 + n - 1}",
                count=outside.size)
    ii = i[inw].astype(np.int64)
    vv = v[inw]
    order = np.argsort(ii, kind="stable")
    ii, vv = ii[order], vv[order]
    uniq, first, cnt = np.unique(ii, return_index=True, return_counts=True)
    out[uniq] = vv[first]
    held[uniq] = True
    dup = np.flatnonzero(cnt > 1)
    if not dup.size:
        return out, held, None
    identical, conflicting = 0, []
    for u, f, c in zip(uniq[dup], first[dup], cnt[dup]):
        grp = vv[f:f + c]
        if all(np.array_equal(grp[0], g, equal_nan=True) for g in grp[1:]):
            identical += 1
        else:
            conflicting.append(int(u) + k0)
            out[u] = np.nan
            held[u] = False
    report = {"rows": int((cnt[dup] - 1).sum()), "samples": int(dup.size),
              "identical": identical, "conflicting": len(conflicting),
              "conflicting_k": conflicting[:LIST_MAX]}
    return out, held, report


def _read_bag(path, bases=None):
    """(namespace, {base: [(t, msgtype, bytes)]}, typestore); ValueError if unreadable."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    raw: dict[str, list] = {}
    try:
        with Reader(path) as reader:
            ns = _namespace([c.topic for c in reader.connections])

            def base_of(topic):
                return topic[len(ns):] if ns and topic.startswith(ns + "/") else topic

            conns = [c for c in reader.connections if bases is None or base_of(c.topic) in bases]
            if conns:
                for conn, t, data in reader.messages(connections=conns):
                    raw.setdefault(base_of(conn.topic), []).append((t, conn.msgtype, data))
    except Exception as ex:  # rosbags raises ReaderError, OSError, ... for a broken bag
        raise ValueError(f"{path}: cannot read the bag: {ex}") from None
    return ns, raw, ts


def _check_window(k0, n) -> tuple[int, int]:
    for name, v, lo in (("k0", k0, 0), ("n", n, 1)):
        if not (isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)
                and math.isfinite(v) and v == int(v) and lo <= v < K_LIMIT):
            raise ValueError(f"trial window: {name} = {v!r} is not an integer >= {lo}")
    return int(k0), int(n)


def load_bag(path: str | Path, k0: int | None = None, n: int | None = None,
             topics=None) -> TrialData:
    """Read a trial bag with rosbags into :class:`TrialData` (bad rows: module doc).

    ``k0``/``n`` default to the bag's last valid /trial message (else the span of the
    valid /e samples). ``topics``: only these base topics (e.g. :data:`REQUIRED`), faster.
    ValueError (naming the bag) if it cannot be read or the window is unknown.
    """
    if k0 is not None and n is not None:
        _check_window(k0, n)
    bases = None
    if topics is not None:
        bases = set(topics) | ({"/trial", "/e"} if k0 is None or n is None else set())
    ns, raw, ts = _read_bag(path, bases)
    rej = _Rejects()
    counts = {b: len(v) for b, v in raw.items()}
    events = {b: _read_events(b, raw[b], rej, ts) for b in EVENTS if b in raw}
    events = {b: v for b, v in events.items() if v}
    parsed = {}
    for base, (_key, width) in STREAMS.items():
        if base in raw and (topics is None or base in topics or base == "/e"):
            parsed[base] = _parse_f64_stream(base, raw[base], width, rej)
    for base in JOINT_STREAMS:
        if base in raw and (topics is None or base in topics):
            parsed[base] = _parse_joint_stream(base, raw[base], rej, ts)
    if (k0 is None or n is None) and events.get("/trial"):
        d = events["/trial"][-1][1]
        k0 = int(d[1]) if k0 is None else k0
        n = (int(d[2]) or None) if n is None else n   # n = 0: "the whole plan", unknown
    if k0 is None or n is None:
        ke = parsed["/e"][0] if "/e" in parsed else np.empty(0)
        ke = ke[_valid_k(ke)]
        if k0 is not None:
            ke = ke[ke >= k0]
        if not ke.size:
            raise ValueError(f"{path}: no valid /trial message and no valid /e sample: "
                             "the trial window k0, n is unknown")
        k0 = int(ke.min()) if k0 is None else k0
        n = int(ke.max()) - int(k0) + 1 if n is None else n
    k0, n = _check_window(k0, n)
    td = TrialData(k0=k0, n=n, events=events, counts=counts, namespace=ns)
    for base, (k, v, j) in parsed.items():
        if topics is not None and base not in topics:
            continue
        out, held, dup = _select(base, k, v, j, k0, n, rej,
                                 check_values=base not in JOINT_STREAMS,
                                 times=[m[0] for m in raw[base]])
        if base in JOINT_STREAMS:
            key = JOINT_STREAMS[base]
            td.arrays[key + "_q"], td.arrays[key + "_qd"], td.arrays[key + "_tau"] = (
                out[:, 0:3], out[:, 3:6], out[:, 6:9])
        else:
            td.arrays[STREAMS[base][0]] = out
        td.seen[base] = held
        if dup is not None:
            td.duplicates[base] = dup
    td.rejected = rej.by_topic
    return td


def ownership(schedule, k0: int, n: int) -> dict | None:
    """Owner of each sample k0 … k0+n−1 from /schedule entries [(k_from, [k_from, owner])]
    (the entry with the largest k_from <= k; ties: the later entry): samples per owner
    name and the first sample the controller does not own. None without entries."""
    if not schedule:
        return None
    kf = np.array([float(d[0]) for _k, d in schedule])
    own = np.array([int(d[1]) for _k, d in schedule])
    order = np.argsort(kf, kind="stable")
    kf, own = kf[order], own[order]
    i = np.searchsorted(kf, np.arange(k0, k0 + n, dtype=float), side="right") - 1
    o = np.where(i >= 0, own[np.maximum(i, 0)], 0)
    out = {name: int((o == c).sum()) for c, name in OWNER_NAMES.items()}
    other = np.flatnonzero(o != 2)
    out["first_not_controller"] = int(other[0]) + k0 if other.size else None
    out["entries"] = len(schedule)
    return out


def stream_report(td: TrialData, bases=None) -> dict:
    """Per stream (``bases``, default every stream of the bag plus :data:`REQUIRED`):
    messages in the bag, samples of the window held, missing, first missing k."""
    bases = list(bases) if bases is not None else list(dict.fromkeys([*REQUIRED, *td.seen]))
    out = {}
    for b in bases:
        held = td.recorded(b)
        s = td.seen.get(b)
        first = None
        if held < td.n:
            first = td.k0 if s is None else int(np.argmin(s)) + td.k0
        out[b] = {"rows": int(td.counts.get(b, 0)), "held": held, "missing": td.n - held,
                  "first_missing": first}
    return out


def _completeness(td: TrialData, bases=None) -> dict:
    streams = stream_report(td, bases)
    return {"k0": td.k0, "n": td.n, "required": list(REQUIRED),
            "complete": all(streams[b]["missing"] == 0 for b in REQUIRED),
            "streams": streams,
            "rejected": {b: v for b, v in td.rejected.items() if b in streams},
            "duplicates": {b: v for b, v in td.duplicates.items() if b in streams}}


def completeness(bag_path: str | Path, k0: int, n: int) -> dict:
    """Which samples of k0 … k0+n−1 the required streams (/joint_states, /tau, /q_r, /e)
    of the bag hold (valid, finite, unambiguous; module doc): ``complete`` (all of them),
    per stream ``{rows, held, missing, first_missing}``, and the rejected and duplicated
    rows of those streams. Reads only those topics (for the runner, after a trial)."""
    k0, n = _check_window(k0, n)
    return _completeness(load_bag(bag_path, k0, n, topics=REQUIRED), REQUIRED)


def summarize_trial(td: TrialData, tau_max=None) -> dict:
    """:func:`summarize` of a loaded trial plus completeness, rejected rows, duplicates
    and ownership (module doc)."""
    if td.e is None or td.q_r is None:
        missing = [b for b, k in (("/e", td.e), ("/q_r", td.q_r)) if k is None]
        raise ValueError(f"trial bag has no {' and no '.join(missing)} samples")
    if tau_max is None:
        from rrr_kinematics.description import load_description

        tau_max = load_description().tau_max
    s = summarize(td.e, td.q_r, td.tip_true, td.tau_cmd, tau_max)
    s["k0"], s["n"] = td.k0, td.n
    s["duration_s"] = td.n * Ts
    s["recorded"] = {b: td.recorded(b) for b in td.seen}
    s["missing"] = {b: td.missing(b)[:LIST_MAX] for b in td.seen if td.recorded(b) < td.n}
    c = _completeness(td)
    s["complete"] = c["complete"]
    s["required"] = c["required"]
    s["streams"] = c["streams"]
    s["rejected"] = td.rejected
    s["duplicates"] = td.duplicates
    s["ownership"] = td.ownership()
    return s


ANALYSIS_KEYS = frozenset({
    "samples", "joint_error", "tip_error", "tip_error_true", "saturation", "recorded",
    "missing", "complete", "required", "streams", "rejected", "duplicates", "ownership",
    "bag", "plots", "analysis"})
"""Summary fields the analysis computes (the rest are the caller's metadata)."""


# --- tables ----------------------------------------------------------------------------------
def _f(v, scale=1.0, digits=3) -> str:
    return "–" if v is None or (isinstance(v, float) and math.isnan(v)) else \
        f"{v * scale:.{digits}f}"


def trial_table(rows: list[dict]) -> str:
    """Markdown table, one row per trial summary: joint RMS/max [mrad], tip RMS/max [mm]."""
    head = ("trial", "status", "samples", "e RMS 1/2/3 [mrad]", "e max 1/2/3 [mrad]",
            "tip RMS x/y/z [mm]", "tip max x/y/z [mm]", "true tip RMS x/y/z [mm]",
            "saturated")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for s in rows:
        je, te, tt = s.get("joint_error") or {}, s.get("tip_error") or {}, s.get("tip_error_true")

        def tri(d, key, scale):
            v = (d or {}).get(key)
            return "/".join(_f(x, scale) for x in v) if v else "–"

        sat = s.get("saturation") or {}
        lines.append("| " + " | ".join((
            str(s.get("name", s.get("trial", ""))), str(s.get("status", "")),
            f"{s.get('samples', 0)}/{s.get('n', '?')}",
            tri(je, "rms", 1e3), tri(je, "max", 1e3), tri(te, "rms", 1e3), tri(te, "max", 1e3),
            tri(tt, "rms", 1e3), str(sat.get("samples", "–")))) + " |")
    return "\n".join(lines) + "\n"


def write_summary(folder: str | Path, summary: dict) -> list[Path]:
    """summary.json and summary.md (one-row table plus the details) in ``folder``."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    pj = folder / "summary.json"
    pj.write_text(json.dumps(summary, indent=2, default=_json_default) + "\n")
    pm = folder / "summary.md"
    extra = [f"- {k}: {summary[k]}" for k in ("trajectory", "feedback", "status", "reason",
                                              "k0", "n", "duration_s", "wall_time_s",
                                              "rate_hz", "bag", "complete")
             if k in summary and summary[k] not in (None, "")]
    for b, st in (summary.get("streams") or {}).items():
        if st.get("missing"):
            extra.append(f"- {b}: {st['missing']} of the window's samples missing (first k = "
                         f"{st['first_missing']})")
    for b, r in (summary.get("rejected") or {}).items():
        why = "; ".join(f"{reason} {v['count']} (first: {v['first']})"
                        for reason, v in r["reasons"].items())
        extra.append(f"- rejected {b}: {r['count']} rows: {why}")
    for b, d in (summary.get("duplicates") or {}).items():
        extra.append(f"- duplicates {b}: {d['rows']} extra rows, {d['identical']} samples "
                     f"repeated identically, {d['conflicting']} ambiguous (left out) "
                     f"{d['conflicting_k']}")
    pm.write_text(f"# Trial {summary.get('name', '')}\n\n" + trial_table([summary]) + "\n"
                  + "\n".join(extra) + "\n")
    return [pj, pm]


def _json_default(o):
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


# --- plots -----------------------------------------------------------------------------------
def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_errors(series: dict[str, TrialData], path: str | Path, title: str = "") -> Path:
    """Joint errors (mrad) and tip errors (mm) against trial time, one line per trial."""
    plt = _plt()
    fig, axes = plt.subplots(3, 2, figsize=(12, 8), sharex=True)
    for label, td in series.items():
        t = td.t
        e = td.e
        tip = tip_error(td.q_r, td.q_r - e)
        for j in range(3):
            axes[j, 0].plot(t, e[:, j] * 1e3, lw=0.8, label=label)
            axes[j, 1].plot(t, tip[:, j] * 1e3, lw=0.8, label=label)
    for j in range(3):
        axes[j, 0].set_ylabel(f"e{j + 1} [mrad]")
        axes[j, 1].set_ylabel(f"tip error {AXES[j]} [mm]")
        for a in axes[j]:
            a.grid(True, alpha=0.3)
    axes[2, 0].set_xlabel("trial time [s]")
    axes[2, 1].set_xlabel("trial time [s]")
    axes[0, 0].legend(loc="upper right", fontsize=8)
    fig.suptitle(title or "joint errors e = q_r − q and tip errors FK(q_r) − FK(q)")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_tip_path(series: dict[str, TrialData], path: str | Path, title: str = "",
                  magnify: float = 50.0) -> Path:
    """Tip path in the writing plane (x–z): the reference and, per trial, the actual path
    FK(q) (left) and the error magnified ``magnify`` times around the reference (right)."""
    from rrr_kinematics.kinematics import forward

    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(13, 5))
    ref_drawn = False
    for label, td in series.items():
        q_r, e = td.q_r, td.e
        ok = np.isfinite(q_r).all(axis=1) & np.isfinite(e).all(axis=1)
        p_ref = forward(q_r[ok])
        p_act = forward(q_r[ok] - e[ok])
        if not ref_drawn:
            for a in axes:
                a.plot(p_ref[:, 0], p_ref[:, 2], "k-", lw=1.0, label="reference FK(q_r)")
            ref_drawn = True
        axes[0].plot(p_act[:, 0], p_act[:, 2], lw=0.8, label=f"{label}: FK(q)")
        mag = p_ref + magnify * (p_act - p_ref)
        axes[1].plot(mag[:, 0], mag[:, 2], lw=0.8, label=f"{label}: error ×{magnify:g}")
        if td.tip_true is not None:
            tt = td.tip_true[ok]
            if np.isfinite(tt).all():
                magt = p_ref + magnify * (tt - p_ref)
                axes[1].plot(magt[:, 0], magt[:, 2], lw=0.6, ls=":",
                             label=f"{label}: true tip error ×{magnify:g}")
    for a, name in zip(axes, ("tip path", f"tip error magnified ×{magnify:g}")):
        a.set_xlabel("x [m]")
        a.set_ylabel("z [m]")
        a.set_aspect("equal", adjustable="datalim")
        a.grid(True, alpha=0.3)
        a.legend(fontsize=8, loc="best")
        a.set_title(name)
    fig.suptitle(title or "tip path in the writing plane (x–z)")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_meta(folder: str | Path, meta: dict) -> Path:
    """``folder``/meta.json: the caller's (the runner's) fields of a trial."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / META_FILE
    path.write_text(json.dumps(meta, indent=2, default=_json_default) + "\n")
    return path


def read_meta(folder: str | Path) -> dict:
    """The trial's metadata: ``folder``/meta.json, else (a folder written before it
    existed) the fields of ``folder``/summary.json the analysis does not compute; {} if
    neither. ValueError naming the file if it is not a JSON object."""
    folder = Path(folder)
    for name, strip in ((META_FILE, False), ("summary.json", True)):
        path = folder / name
        if not path.exists():
            continue
        try:
            doc = json.loads(path.read_text())
        except ValueError as ex:
            raise ValueError(f"{path}: not JSON ({ex})") from None
        if not isinstance(doc, dict):
            raise ValueError(f"{path}: expected a JSON object, got {type(doc).__name__}")
        return {k: v for k, v in doc.items() if not (strip and k in ANALYSIS_KEYS)}
    return {}


def update_meta(folder: str | Path, fields: dict) -> dict:
    """Set the caller's ``fields`` (e.g. a status and reason decided after the analysis)
    in meta.json and in summary.json/.md of ``folder``, so a re-analysis keeps them;
    returns the updated summary."""
    folder = Path(folder)
    write_meta(folder, {**read_meta(folder), **fields})
    path = folder / "summary.json"
    try:
        s = json.loads(path.read_text()) if path.exists() else {}
    except ValueError as ex:
        raise ValueError(f"{path}: not JSON ({ex})") from None
    s = {**(s if isinstance(s, dict) else {}), **fields}
    write_summary(folder, s)
    return s


def analyse_folder(folder: str | Path, bag: str | Path | None = None, meta: dict | None = None,
                   plots: bool = True) -> dict:
    """Load ``folder``/bag, write summary.json/.md and the two plots; return the summary.

    ``meta`` (the runner's fields) is merged over the stored ones (:func:`read_meta`) and
    written to meta.json first (kept even if the analysis fails), so a re-analysis with
    ``meta`` None keeps every field. The summary is the metadata plus the analysis."""
    folder = Path(folder)
    bag = Path(bag) if bag is not None else folder / "bag"
    meta = {**read_meta(folder), **(meta or {})}
    if meta:
        write_meta(folder, meta)
    td = load_bag(bag, meta.get("k0"), meta.get("n"))
    s = {**meta, **summarize_trial(td)}
    s["bag"] = str(bag)
    files = []
    if plots and s["samples"] > 0:
        name = s.get("name", folder.name)
        files.append(plot_errors({name: td}, folder / "errors.png", f"{name}: errors"))
        files.append(plot_tip_path({name: td}, folder / "tip_path.png", f"{name}: tip path"))
    s["plots"] = [str(f) for f in files]
    write_summary(folder, s)
    return s


def compare_table(summaries: dict[str, dict]) -> str:
    """Markdown table comparing trials (columns) metric by metric (rows): joint error RMS
    and max per joint [mrad], tip error RMS and max in x, y, z [mm] (and the true tip RMS
    if recorded), saturated samples; with two trials also the ratio first/second."""
    labels = list(summaries)
    rows = []
    for key, what, unit, scale, names in (
            ("joint_error", "rms", "mrad", 1e3, ("e1", "e2", "e3")),
            ("joint_error", "max", "mrad", 1e3, ("e1", "e2", "e3")),
            ("tip_error", "rms", "mm", 1e3, AXES),
            ("tip_error", "max", "mm", 1e3, AXES),
            ("tip_error_true", "rms", "mm", 1e3, AXES)):
        for i, nm in enumerate(names):
            vals = []
            for lb in labels:
                d = summaries[lb].get(key) or {}
                v = d.get(what)
                vals.append(v[i] * scale if v else math.nan)
            if all(math.isnan(v) for v in vals):
                continue
            label = {"joint_error": "joint", "tip_error": "tip", "tip_error_true": "true tip"}[key]
            rows.append((f"{label} {nm} {what.upper() if what == 'rms' else what} [{unit}]", vals))
    sat = [(summaries[lb].get("saturation") or {}).get("samples", math.nan) for lb in labels]
    rows.append(("saturated samples", [float(v) for v in sat]))
    two = len(labels) == 2
    head = ["metric", *labels] + ([f"{labels[0]}/{labels[1]}"] if two else [])
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, vals in rows:
        cells = [name] + [("–" if math.isnan(v) else (f"{v:.0f}" if name.startswith("sat")
                                                       else f"{v:.3f}")) for v in vals]
        if two:
            a, b = vals
            cells.append("–" if (math.isnan(a) or math.isnan(b) or b == 0) else f"{a / b:.2f}")
        out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out) + "\n"


def main(argv=None) -> int:
    """``python -m rrr_bringup.analysis <trial folder or bag> ...``: (re)write the summaries
    (every field of the runner is kept: meta.json). Exit 1 if a trial cannot be analysed
    (its summary is left as it was)."""
    import argparse

    ap = argparse.ArgumentParser(description="Summarise trial bags (summary.json/.md, plots).")
    ap.add_argument("paths", nargs="+", help="trial folders (with bag/) or bag folders")
    ap.add_argument("--no-plots", action="store_true")
    args = ap.parse_args(argv)
    rows, failed = [], 0
    for p in map(Path, args.paths):
        folder, bag = (p.parent, p) if (p / "metadata.yaml").exists() else (p, p / "bag")
        try:
            rows.append(analyse_folder(folder, bag, plots=not args.no_plots))
        except ValueError as ex:
            print(f"analysis of {folder} failed, summary left as it was: {ex}", file=sys.stderr)
            failed += 1
    if rows:
        print(trial_table(rows))
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
