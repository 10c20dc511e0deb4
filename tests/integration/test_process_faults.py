"""Process faults (issue #13 item 3): a node killed mid-trial, a stalled plant, the trial
runner killed, Ctrl-C in every phase — each over real DDS, with ``rrr-trial --bringup`` as
a user starts it (lock-step, seed 3, one circle), and each ending in the state docs/faults.md
states for it:

- the trial is marked (``aborted``, ``interrupted``, or ``killed`` once rrr-bag-recover ran)
  and never reported finished unless it has every sample; a stalled plant (SIGSTOP 2 s,
  shorter than the runner's fault_timeout) is waited for and the trial finishes complete;
- the bag is readable (rosbags; after a SIGKILL of the runner, after rrr-bag-recover) and
  holds what was recorded;
- the torque is safe within a stated bound, in samples after the fault's sample (the last
  /joint_states sample before the signal): the controller holds the last reference at rest
  (its ref_timeout fault), the plant applies zero torque (its command timeout), or the plant
  has stopped with its process (on a real arm the amplifiers' own watchdog);
- no process of the graph is left behind (PDEATHSIG for a killed runner).

Each case writes what it measured to out/test-logs/test_process_faults/outcomes.md.
"""
from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from loop_helpers import graph_processes

from rrr_bringup.recorder import CHECKPOINT_PERIOD, joint_state_fields, k_of_joint_state
from rrr_common import topics as T
from rrr_common.testing.recorder import Recorder
from rrr_kinematics.description import load_description

ROOT = Path(__file__).resolve().parents[2]
LOGS = ROOT / "out" / "test-logs" / "test_process_faults"
BIN = Path(sys.executable).parent
SETS = ["trajectory_node.circle.n_circles=1", "trajectory_node.circle.tf=1.5"]
EXE = {"loop": "rrr-container", "trajectory_node": "trajectory_node", "ik_node": "ik_node",
       # with --separate (every node its own process) the loop's members one by one
       "plant_node": "plant_node", "controller_node": "controller_node",
       "homing_node": "homing_node"}
LOOP_MEMBERS = ("plant_node", "controller_node", "homing_node", "trajectory_node", "ik_node")
"""The lock-step loop process's nodes (bringup.yaml processes.lockstep.loop)"""
# bounds the docs state (docs/faults.md "Process faults"), in samples after the fault
STOP_BOUND = 1000    # samples from the fault to a safe torque: measured ≤ 455, quiet and with
#                      two CPU hogs (docs/faults.md "Process faults"); about twice that
GONE_AFTER = 15.0    # [s] every graph process has exited by then
CHECKPOINTED_AFTER = CHECKPOINT_PERIOD + 1.0  # [s] a progress line this old is in the bag


def _pids(ns: str) -> dict[int, str]:
    """PID -> executable name of the processes whose command line has ``__ns:=<ns>``."""
    out = {}
    for pid, cmd in graph_processes(ns).items():
        names = [Path(c).name for c in cmd[:2]]
        out[pid] = next((n for n in names if n in EXE.values()), names[-1])
    return out


def _pid_of(ns: str, proc: str) -> int:
    hits = [p for p, n in _pids(ns).items() if n == EXE[proc]]
    assert len(hits) == 1, f"{proc}: {len(hits)} processes ({_pids(ns)})"
    return hits[0]


class Bringup:
    """``rrr-trial --bringup`` in its own session (a terminal's Ctrl-C reaches it alone: the
    graph's processes have sessions of their own), its stdout read line by line, and an
    observer of /joint_states (sample, applied torque) in this process."""

    def __init__(self, request, ns: str, out: Path, trials: int = 1, separate: bool = False,
                 sets=()):
        self.ns, self.out = ns, out
        self.log_dir = LOGS / re.sub(r"[^\w.-]", "_", request.node.name)
        cmd = [str(BIN / "rrr-trial"), "--bringup", "--trajectory", "circle", "--namespace", ns,
               "--out", str(out), "--log-dir", str(self.log_dir), "--trials", str(trials),
               "--no-plots"]
        cmd += ["--separate"] if separate else []
        for s in (*SETS, *sets):  # a later --set of the same parameter wins
            cmd += ["--set", s]
        self.err_path = out.parent / f"{out.name}.stderr"
        self._err = open(self.err_path, "w")
        self.obs = Recorder([T.JOINT_STATES], namespace=ns, depth=T.JOINT_STATES.qos.depth)
        # a terminal's Ctrl-C reaches a process whose SIGINT is at its default; a test run
        # from a script's background job (CI) inherits SIGINT ignored: reset it for rrr-trial
        self.p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=self._err, text=True,
                                  cwd=out.parent, start_new_session=True,
                                  preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
                                  env={**os.environ, "PYTHONUNBUFFERED": "1"})
        self.lines: list[tuple[float, str]] = []
        self.progress: list[tuple[float, int, int, str]] = []  # (t, done, n, trial name)
        self._th = threading.Thread(target=self._read, daemon=True)
        self._th.start()

    def _read(self):
        for ln in self.p.stdout:
            now = time.monotonic()
            self.lines.append((now, ln))
            m = re.search(r"\[trial\] (\S+): (\d+)/(\d+) samples", ln)
            if m:
                self.progress.append((now, int(m.group(2)), int(m.group(3)), m.group(1)))

    def wait_for(self, what: str, cond, timeout: float = 180.0):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if cond():
                return
            if self.p.poll() is not None:
                pytest.fail(f"rrr-trial ended (rc {self.p.returncode}) before {what}:\n"
                            + self.tail())
            time.sleep(0.02)
        pytest.fail(f"never {what}:\n" + self.tail())

    def mid_trial(self, trial: int = 1):
        """Wait until trial ``trial`` is a fifth of its way and not yet half: the plant's
        sample (this process's /joint_states observer) against the trial's k0 and n (the
        runner's "trial N from k0 = K (..., n = N)" line). Not the runner's progress lines:
        one every 0.5 s, they stepped over the window when the whole-graph loop ran the
        3001 samples at about 1900 samples/s (4.6 %, then 50.4 %: CI with two CPU hogs)."""
        pat = re.compile(rf"trial {trial} from k0 = (\d+) \(.*n = (\d+|plan)\)")

        def cond():
            m = next((m for m in map(pat.search, (ln for _, ln in list(self.lines))) if m),
                     None)
            mine = [p for p in self.progress if p[3].startswith(f"{trial:02d}_")]
            if m is None or (m.group(2) == "plan" and not mine):
                return False
            k0 = int(m.group(1))
            n = int(m.group(2)) if m.group(2) != "plan" else mine[-1][2]
            return n // 5 <= self.k_now() - k0 < n // 2
        self.wait_for(f"trial {trial} under way", cond)

    def said(self, pattern: str) -> bool:
        return any(re.search(pattern, ln) for _, ln in self.lines)

    def k_now(self) -> int:
        raw = self.obs.raw(T.JOINT_STATES)
        return k_of_joint_state(raw[-1]) if raw else -1

    def efforts(self) -> list[tuple[int, tuple]]:
        return [(k_of_joint_state(b), joint_state_fields(b)[4])
                for b in self.obs.raw(T.JOINT_STATES)]

    def finish(self, timeout: float = 90.0) -> int:
        try:
            rc = self.p.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.p.kill()
            pytest.fail(f"rrr-trial did not end within {timeout:g} s:\n" + self.tail())
        self._th.join(5.0)
        return rc

    def gone(self) -> float:
        """Seconds until no graph process is left (fails after GONE_AFTER)."""
        t0 = time.monotonic()
        while _pids(self.ns) and time.monotonic() - t0 < GONE_AFTER:
            time.sleep(0.1)
        left = _pids(self.ns)
        for pid in left:   # do not leave them to the next test
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        assert not left, f"graph processes left behind: {left}"
        return time.monotonic() - t0

    def tail(self, n: int = 25) -> str:
        err = self.err_path.read_text() if self.err_path.exists() else ""
        return "".join(ln for _, ln in self.lines[-n:]) + "\nstderr:\n" + err[-3000:]

    def close(self):
        if self.p.poll() is None:
            self.p.kill()
            self.p.wait(10)
        self.obs.stop()
        self._err.close()
        for pid in _pids(self.ns):
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass


def _summary(folder: Path) -> dict:
    return json.loads((folder / "summary.json").read_text())


def _bag_count(folder: Path, topic: str) -> int:
    """Messages of ``topic`` in the trial's bag, read with rosbags (raises if unreadable)."""
    from rosbags.highlevel import AnyReader
    with AnyReader([folder / "bag"]) as r:
        return sum(1 for c, _, _ in r.messages() if c.topic == topic)


def _log_sample(log: Path, pattern: str) -> int | None:
    """The sample of the first line of ``log`` matching ``pattern`` (group 1)."""
    if not log.exists():
        return None
    m = re.search(pattern, log.read_text(errors="replace"))
    return int(m.group(1)) if m else None


def _check_torques(b: Bringup, k_f: int) -> None:
    """Every torque the plant applied after the fault is finite and within the motor limits."""
    TAU_MAX = load_description().tau_max
    bad = [(k, e) for k, e in b.efforts() if k >= k_f and not all(
        math.isfinite(v) and abs(v) <= m + 1e-9 for v, m in zip(e, TAU_MAX))]
    assert not bad, f"{len(bad)} samples with an unsafe torque, first {bad[0]}"


def _outcome(case: str, **fields) -> None:
    LOGS.mkdir(parents=True, exist_ok=True)
    path = LOGS / "outcomes.md"
    with open(path, "a") as f:
        f.write(f"- {case}: " + ", ".join(f"{k} {v}" for k, v in fields.items()) + "\n")


@pytest.fixture
def run(request, ns, tmp_path):
    runs = []

    def start(trials=1, separate=False, sets=()):
        b = Bringup(request, ns, tmp_path / "trials", trials, separate, sets)
        runs.append(b)
        return b
    yield start
    for b in runs:
        b.close()


# --- a node of the graph killed mid-trial ------------------------------------------------------
@pytest.mark.parametrize("proc, sig", [
    (p, s) for p in ("loop", *LOOP_MEMBERS)
    for s in ("SIGKILL", "SIGTERM")], ids=lambda v: v)
def test_a_node_killed_mid_trial(run, ns, proc, sig):
    """The default lock-step layout runs the whole graph in one process (``loop``): a
    fault there takes every node. With --separate each of them is killed alone."""
    separate = proc in LOOP_MEMBERS
    b = run(separate=separate)
    b.mid_trial()
    k_f = b.k_now()
    os.kill(_pid_of(ns, proc), getattr(signal, sig))
    rc = b.finish()
    k_end = b.k_now()
    t_gone = b.gone()
    folder = next(b.out.glob("01_*"))
    s = _summary(folder)
    assert rc == 1, f"rc {rc}\n" + b.tail()
    assert s["status"] == "aborted", s
    assert proc in s["reason"], s["reason"]
    n_e = _bag_count(folder, ns + T.E.name)
    assert 0 < n_e < s["n"], (n_e, s["n"])
    ctl_log = b.log_dir / ("controller_node.log" if separate else "loop.log")
    plant_log = b.log_dir / ("plant_node.log" if separate else "loop.log")
    ends = {  # the first safe state reached after the fault, in samples after it
        "controller holds the last reference at rest (its ref_timeout)":
            _log_sample(ctl_log, r"no q_r for sample (\d+) within reference_timeout"),
        "plant applies zero torque (its command_timeout)":
            _log_sample(plant_log, r"no \S+ command for sample (\d+)"),
        "plant stopped (the runner stopped the graph)": k_end}
    how, k_safe = min(((h, k) for h, k in ends.items() if k is not None), key=lambda e: e[1])
    safe = k_safe - k_f
    assert 0 <= safe <= STOP_BOUND, (k_f, ends)
    if proc != "controller_node":   # the plant lost its torque owner only if it died
        assert ends["plant applies zero torque (its command_timeout)"] is None, ends
    _check_torques(b, k_f)
    layout = "separate processes" if separate else "default layout"
    _outcome(f"{proc}-{sig} ({layout})", rc=rc, status=s["status"],
             reason=f"'{s['reason'].splitlines()[0][:90]}'", bag_e=f"{n_e}/{s['n']}",
             safe=f"{safe} samples ({how})", processes_gone=f"{t_gone:.1f} s")


# --- the plant stalled -------------------------------------------------------------------------
def test_a_plant_stalled_for_2_s_is_waited_for(run, ns):
    """SIGSTOP the loop process (the whole graph but the runner) for 2 s mid-trial, then SIGCONT:
    in lock-step the rest of the graph waits (nothing is lost, nothing substituted) and the
    trial finishes complete (the runner's fault_timeout is 5 s)."""
    b = run()
    b.mid_trial()
    pid = _pid_of(ns, "loop")
    k_f = b.k_now()
    os.kill(pid, signal.SIGSTOP)
    try:
        time.sleep(2.0)
        k_stalled = b.k_now()
    finally:
        os.kill(pid, signal.SIGCONT)
    rc = b.finish()
    b.gone()
    folder = next(b.out.glob("01_*"))
    s = _summary(folder)
    assert rc == 0 and s["status"] == "finished" and s["complete"], (rc, s.get("reason"))
    assert _bag_count(folder, ns + T.E.name) == s["n"]
    # while stopped the plant published nothing (the observer's queue may hold a few)
    assert k_stalled - k_f <= STOP_BOUND, (k_f, k_stalled)
    loop_log = (b.log_dir / "loop.log").read_text(errors="replace")
    assert "applying zero torque" not in loop_log
    _outcome("loop-SIGSTOP-2s", rc=rc, status=s["status"], complete=s["complete"],
             samples_while_stopped=k_stalled - k_f, bag_e=f"{s['n']}/{s['n']}")


# --- the trial runner killed -------------------------------------------------------------------
def test_the_runner_killed_leaves_a_recoverable_bag_and_no_process(run, ns):
    """SIGKILL to rrr-trial mid-trial: nothing can be caught. The graph's processes go with
    it (PDEATHSIG), the trial's summary still says running, and rrr-bag-recover makes the bag
    readable with every sample the runner had checkpointed: at least those of a progress line
    printed CHECKPOINTED_AFTER before the kill (a checkpoint every CHECKPOINT_PERIOD, 0.5 s,
    of the runner's wall clock, plus a second for a loaded machine). The trial is long
    enough to be still under way then at any lock-step rate up to 4000 samples/s: 13500
    samples (8 circles), 3.4 s of wall time there, against the 3000 of the other tests'
    trials, which the whole-graph loop can run in 1.5 s: then the trial had finished
    before the runner was killed."""
    b = run(sets=["trajectory_node.circle.n_circles=8"])
    b.mid_trial()

    def settled():  # a progress line of trial 1 old enough that a checkpoint followed it
        old = [p for p in b.progress if p[3].startswith("01_")
               and p[0] <= time.monotonic() - CHECKPOINTED_AFTER]
        return bool(old) and old[-1][1] >= old[-1][2] // 10
    b.wait_for("a progress line checkpointed since", settled)
    t_kill = time.monotonic()
    done_before = [p for p in b.progress if p[3].startswith("01_")
                   and p[0] <= t_kill - CHECKPOINTED_AFTER][-1][1]
    last = [p for p in b.progress if p[3].startswith("01_")][-1]
    assert last[1] < last[2], (  # n/n: only the trial's final line
        "the trial ended before the runner could be killed mid-trial: make it longer", last)
    k_f = b.k_now()
    os.kill(b.p.pid, signal.SIGKILL)
    rc = b.finish()
    assert rc == -signal.SIGKILL
    t_gone = b.gone()
    k_end = b.k_now()
    folder = next(b.out.glob("01_*"))
    assert _summary(folder)["status"] == "running"
    r = subprocess.run([str(BIN / "rrr-bag-recover"), str(b.out)], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    s = _summary(folder)
    assert s["status"] == "killed" and "rrr-bag-recover" in s["reason"], s
    n_e = _bag_count(folder, ns + T.E.name)
    assert done_before - 1 <= n_e <= s["n"], (done_before, n_e)
    assert s["samples"] >= done_before - 1
    assert json.loads((b.out / "summary.json").read_text())[0]["status"] == "killed"
    assert k_end - k_f <= STOP_BOUND, (k_f, k_end)   # the graph stopped soon after
    _outcome("runner-SIGKILL", rc=rc, status="running -> killed (rrr-bag-recover)",
             bag_e=f"{n_e}/{s['n']} (progress {done_before} {CHECKPOINTED_AFTER:g} s before)",
             safe=f"{k_end - k_f} samples (the graph ended with its parent, PDEATHSIG)",
             processes_gone=f"{t_gone:.1f} s")


# --- Ctrl-C in every phase ---------------------------------------------------------------------
@pytest.mark.parametrize("phase", ["homing", "trial", "closing", "between_trials"])
def test_ctrl_c(run, ns, phase):
    """SIGINT to rrr-trial (a terminal's Ctrl-C: the graph's processes have their own
    sessions, the runner stops them) while homing, mid-trial, right after the trial's last
    sample (while the runner closes it), or while homing for trial 2: exit 130, the trial
    under way interrupted with a closed bag, a finished one left finished, a summary of all,
    no process left."""
    b = run(trials=2 if phase == "between_trials" else 1)
    if phase == "homing":
        b.wait_for("the plant publishing", lambda: b.k_now() >= 50)
        assert not b.said("homed at sample")
    elif phase == "trial":
        b.mid_trial()
    elif phase == "between_trials":   # trial 2 started: its folder made, homing under way
        b.wait_for("trial 2 started", lambda: any(b.out.glob("02_*")))
    else:                             # the last sample recorded: trial 1 is being closed
        b.wait_for("trial 1 recorded", lambda: any(p[3].startswith("01_") and p[1] == p[2]
                                                   for p in b.progress))
    k_f = b.k_now()
    os.kill(b.p.pid, signal.SIGINT)
    rc = b.finish()
    k_end = b.k_now()
    t_gone = b.gone()
    # closing: the signal is held until the trial's result is whole, then ends the run
    # (exit 130), or it came after the analysis (exit 0); the trial is finished either way
    assert rc == 130 or (phase == "closing" and rc == 0), f"rc {rc}\n" + b.tail()
    rows = json.loads((b.out / "summary.json").read_text())
    folders = sorted(b.out.glob("0*_*"))
    want = {"homing": ["interrupted"], "trial": ["interrupted"], "closing": ["finished"],
            "between_trials": ["finished", "interrupted"]}[phase]
    assert [r["status"] for r in rows] == want, rows
    assert len(folders) == len(want), folders
    for f, status in zip(folders, want):
        s = _summary(f)                   # each trial's own summary agrees with the table
        assert s["status"] == status, (f.name, s["status"], s.get("reason"))
        n_e = _bag_count(f, ns + T.E.name)  # readable
        if status == "finished":
            assert n_e == s["n"] and s["complete"], (f.name, n_e, s["n"])
    last = _summary(folders[-1])
    if phase != "closing":
        assert last["reason"].startswith("SIGINT at sample"), last["reason"]
    if phase == "trial":
        assert 0 < _bag_count(folders[-1], ns + T.E.name) < last["n"]
    elif phase in ("homing", "between_trials"):
        assert "before homing was done" in last["reason"], last["reason"]
        assert _bag_count(folders[-1], ns + T.E.name) == 0
    assert k_end - k_f <= STOP_BOUND, (k_f, k_end)
    _outcome(f"ctrl_c-{phase}", rc=rc, statuses="/".join(want),
             safe=f"{k_end - k_f} samples (the graph stopped: SIGINT, grace, SIGKILL)",
             processes_gone=f"{t_gone:.1f} s")
