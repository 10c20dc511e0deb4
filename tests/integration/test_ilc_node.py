"""ilc_node (rrr_ilc) on a running graph over real DDS, lock-step (docs/learning.md).

The graph is brought up alone (plant, controller, trajectory, IK, homing: homing homes by
itself); ilc_node attaches to it as its own process with the packaged params file. One
session of a 2 s circle, PD, the packaged learning filters:

1. a bad parameter stops the node with one line naming it (exit 2), nothing written;
2. the node is killed (SIGKILL, RRR_ILC_KILL_AT) right after trial 2's bag is complete,
   before its update; started again with resume, it learns from that bag (u_003 is what
   the law computes from bag 2, bit for bit: what the uninterrupted session computes);
3. killed again at trial 3's first recorded sample: on resume trial 3 is marked failed
   (cut short, never learnt from), the next trial runs u_003
   again and u_005 is the law's update of u_003 from that trial's bag;
4. then 2 repeated trials without learning: the report has the reproducible /
   non-reproducible decomposition.

Every learnt u is checked against an offline recomputation from the bags (IlcLaw with the
trial's Q cut-offs and gain), and every bag's applied u_ilc (/controller/state) against
the u file (rrr_ilc.cli.learn.read_trial). The error RMS falls from trial to trial. The
plant holds a sample at most 10 s for a recorder that vanished (recorder_timeout; the
default 30 s would only make the test wait longer after the kill during trial 3).
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np

from rrr_bringup.graph import Graph
from rrr_common.paths import config_path
from rrr_ilc.cli.identify import SESSION_WAITS
from rrr_ilc.cli.learn import KILL_AT_ENV, read_trial
from rrr_ilc.filters import load_filters
from rrr_ilc.laws import IlcLaw

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent
CIRCLE = ["trajectory_node.type=circle", "trajectory_node.circle.n_circles=1"]


def _ilc(ns, folder: Path, log: Path, *params, kill_at: str = "", timeout: float = 400):
    args = [str(BIN / "ilc_node"), "--ros-args", "-r", f"__ns:={ns}",
            "--params-file", str(config_path("rrr_ilc", "ilc_node.yaml")),
            "-p", f"session_dir:={folder}", "-p", "trajectory:=circle"]
    for p in params:
        args += ["-p", p]
    env = dict(os.environ)
    env.pop(KILL_AT_ENV, None)
    if kill_at:
        env[KILL_AT_ENV] = kill_at
    with open(log, "wb") as f:
        rc = subprocess.run(args, stdout=f, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                            env=env, cwd=ROOT, timeout=timeout).returncode
    return rc, log.read_text(errors="replace")


def _manifest(folder: Path) -> dict:
    return json.loads((folder / "manifest.json").read_text())


def _trial(man: dict, k: int) -> dict:
    return next(t for t in man["trials"] if t["k"] == k)


def _check_update(folder: Path, man: dict, k: int) -> None:
    """u_{k+1} is the law's update of trial k's u from trial k's bag, exactly."""
    t = _trial(man, k)
    u = np.load(folder / t["u_file"])
    e, _ = read_trial(folder / f"trial_{k:03d}" / "bag", u)       # applied u_ilc == u
    np.testing.assert_array_equal(np.load(folder / f"e_{k:03d}.npy"), e)
    law = IlcLaw(load_filters("pd"), 1.0).with_cutoffs(
        {int(j): v for j, v in t["q_cutoffs_next"].items()})
    assert t["action"] == "learn" and t["u_next"] == k + 1, t
    np.testing.assert_array_equal(np.load(folder / f"u_{k + 1:03d}.npy"),
                                  law.update(u, e, t["gain"]))


def test_ilc_node_learns_on_a_running_graph_and_resumes_after_kills(tmp_path, ns):
    folder = tmp_path / "session"
    rc, out = _ilc(ns, folder, tmp_path / "bad.log", "trials:=0")
    assert rc == 2 and "parameter 'trials' must be >= 1, got 0" in out, out
    assert not folder.exists()

    g = Graph(None, mode="lockstep", seed=5, namespace=ns, log_dir=tmp_path / "logs",
              overrides=[*SESSION_WAITS, *CIRCLE, "plant_node.recorder_timeout=10.0"],
              echo="warn")
    with g:
        g.start()
        rc, out = _ilc(ns, folder, tmp_path / "a.log", "trials:=3", kill_at="recorded:2")
        assert rc == -signal.SIGKILL, out[-3000:]
        man = _manifest(folder)
        assert [(t["k"], t["status"]) for t in man["trials"]] == [(1, "ok"), (2, "pending")]
        assert not (folder / "u_003.npy").exists()

        rc, out = _ilc(ns, folder, tmp_path / "b.log", "trials:=3", "resume:=true",
                       kill_at="started:3")
        assert rc == -signal.SIGKILL, out[-3000:]
        assert "learnt from its bag now" in out, out[-3000:]
        man = _manifest(folder)
        assert _trial(man, 2)["status"] == "ok"
        assert "learnt on resume" in _trial(man, 2)["reason"]
        assert _trial(man, 3)["status"] == "pending"

        rc, out = _ilc(ns, folder, tmp_path / "c.log", "trials:=3", "resume:=true",
                       "repeat:=2")
        assert rc == 0, out[-3000:]
        assert "Traceback" not in out
    man = _manifest(folder)
    got = [(t["k"], t["status"], t["u_from"]) for t in man["trials"]]
    assert got == [(1, "ok", 1), (2, "ok", 2), (3, "failed", 3), (4, "ok", 3),
                   (5, "repeat", 5), (6, "repeat", 5)], got
    assert "cut short" in _trial(man, 3)["note"]
    # the cut trial's folder stays (a SIGKILLed recorder cannot close its bag: the MCAP
    # writer holds its chunk in memory; SIGINT / SIGTERM close it, tests/integration/
    # test_trial_faults.py); the next trial has a bag of its own
    assert (folder / "trial_003").is_dir() and (folder / "trial_004" / "bag").is_dir()
    _check_update(folder, man, 1)
    _check_update(folder, man, 2)          # learnt on resume from its bag
    t4 = _trial(man, 4)
    assert t4["u_next"] == 5 and t4["action"] == "learn"
    u3 = np.load(folder / "u_003.npy")
    e4, _ = read_trial(folder / "trial_004" / "bag", u3)
    law = IlcLaw(load_filters("pd"), 1.0).with_cutoffs(
        {int(j): v for j, v in t4["q_cutoffs_next"].items()})
    np.testing.assert_array_equal(np.load(folder / "u_005.npy"), law.update(u3, e4, t4["gain"]))
    rms = [t["rms_total"] for t in man["trials"] if t["status"] == "ok"]
    assert rms[1] < rms[0] / 2 and rms[2] < rms[0] / 2, rms
    rep = json.loads((folder / "report.json").read_text())
    fl = rep["floor"]
    assert fl["K"] == 2 and fl["trials"] == [5, 6]
    for name in ("joint", "tip", "tip_true"):
        assert all(r >= 1.0 for r in fl[name]["ratio"]), fl   # RMS of one trial >= its floor
    assert (folder / "floor.png").exists() and (folder / "report.md").exists()
