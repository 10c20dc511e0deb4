"""rrr-learn over the real node graph (DDS on localhost, lock-step), docs/learning.md.

A short session (3 trials of one 2 s circle, PD, the packaged learning filters): the error
RMS falls from trial to trial; the feedforward each trial ran is in its bag (checked by
rrr-learn sample by sample); the session run again with the same seed (two trials of it)
gives bit-identical learnt feedforwards; and --resume of a finished session with more
trials goes on from the last complete one.
"""
from __future__ import annotations

import json

import numpy as np

from rrr_ilc.cli import learn

SHORT = ["--trajectory", "circle", "--set", "trajectory_node.circle.n_circles=1"]


def _args(out, ns, *extra):
    return [*SHORT, "--out", str(out), "--namespace", ns, "--quiet", "--seed", "4", *extra]


def test_short_session_learns_reproducibly_and_resumes(tmp_path, ns):
    a, b = tmp_path / "a", tmp_path / "b"
    assert learn.main(_args(a, ns, "--trials", "3")) == 0
    man = json.loads((a / "manifest.json").read_text())
    ok = [t for t in man["trials"] if t["status"] == "ok"]
    assert len(ok) == 3
    rms = [t["rms_total"] for t in ok]
    assert rms[1] < rms[0] / 2 and rms[2] < rms[1], rms
    assert (a / "report.md").exists() and (a / "rms_per_trial.png").exists()

    # two trials suffice: u_003 is learnt from a trial that ran a learnt u_002
    assert learn.main(_args(b, ns, "--trials", "2")) == 0
    for k in (2, 3):
        assert np.array_equal(np.load(a / f"u_{k:03d}.npy"), np.load(b / f"u_{k:03d}.npy")), k

    # one more trial on top of the finished session: it runs u_004 and writes u_005
    assert learn.main([*SHORT, "--resume", str(a), "--namespace", ns, "--quiet", "--seed", "4",
                       "--trials", "4"]) == 0
    man = json.loads((a / "manifest.json").read_text())
    ok = [t for t in man["trials"] if t["status"] == "ok"]
    assert len(ok) == 4 and ok[-1]["u_from"] == 4 and (a / "u_005.npy").exists()
