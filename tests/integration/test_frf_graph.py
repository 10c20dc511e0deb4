"""rrr-frf over the real node graph (DDS on localhost, lock-step), docs/frf.md.

- a short session (joint 3 at the two quick postures, 2 recorded periods): every experiment
  one trial with its own bag; trajectory_node took each posture (set on the running node
  between trials) and held it; the excitation the controller applied is what was sent; the
  measured plant P of joint 3 is the double integrator that computed torque leaves at low
  frequency (P (2 pi f)² flat and near -1 in phase from 3 to 15 Hz) with a high coherence; models.yaml holds
  a fitted P⁰S; rrr-ilc-design turns the session into L and Q (or names the frequency and
  posture that stop it) and writes its plots;
- a trajectory parameter change that is invalid (wrong size, a read-only parameter, a
  posture out of reach) is refused with the reason and changes nothing.
"""
from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

from rrr_ilc.cli import frf, ilc_design
from rrr_bringup.analysis import load_bag
from rrr_bringup.graph import Graph
from rrr_bringup.trial import EXIT_REFUSED, TrialError, TrialRunner, TrialSpec


def test_frf_session_measures_joint_3_and_feeds_the_filter_design(tmp_path, ns):
    out = tmp_path / "frf"
    rc = frf.main(["--postures", "quick", "--joints", "3", "--periods", "2", "--out", str(out),
                   "--namespace", ns, "--quiet", "--seed", "2"])
    assert rc == 0
    man = json.loads((out / "manifest.json").read_text())
    exps = man["experiments"]
    assert [e["status"] for e in exps] == ["ok", "ok"]
    for e in exps:
        q_want = np.asarray(e["q"])
        td = load_bag(out / e["name"] / "bag")
        # the held posture is the one set on the running trajectory_node for this trial
        # (reached by the shortest way from home: equal modulo a turn)
        dq = td.arrays["q_r9"][-1, 0:3] - q_want
        assert np.max(np.abs(np.angle(np.exp(1j * dq)))) < 1e-9
        d = np.load(out / e["name"] / "frf.npz")
        f, P = d["f_hz"], d["P"]
        assert np.median(d["PS_coherence"][2]) > 0.9
        band = (f >= 3) & (f <= 15)
        # P (2 pi f)² = -1 for a double integrator: flat within a factor 1.5 over the band
        # (its level is the identified model's inertia over the plant's, friction lowers it
        # at low f) and within 35 degrees of -180 (the loop's 3 samples of delay: 16 at 15 Hz)
        g = -P[band] * (2 * np.pi * f[band]) ** 2
        assert np.max(np.abs(g)) / np.min(np.abs(g)) < 1.5, np.round(np.abs(g), 3)
        assert np.max(np.abs(np.degrees(np.angle(g)))) < 35, np.round(np.degrees(np.angle(g)))
    models = yaml.safe_load((out / "models.yaml").read_text())
    assert "model_PS" in models["joints"][3]
    assert (out / "bode_J3.png").exists() and (out / "report.md").exists()

    dst = tmp_path / "design"
    rc = ilc_design.main(["--frf", str(out), "--out", str(dst)])
    if rc == 0:
        des = json.loads((dst / "design.json").read_text())
        j3 = des["joints"]["3"]
        assert 0 < j3["Q"]["cutoff_hz"] <= 150 and j3["worst"] <= 0.5
        assert (dst / "convergence_J3.png").exists() and (dst / "nyquist_J3.png").exists()
    else:       # a design that cannot meet the margin says so (exit 1) and writes nothing
        assert rc == 1 and not (dst / "design.json").exists()


REFUSED = [({"static.q": [0.0, 1.0]}, "static.q"),     # wrong size
           ({"lead": 10}, "read-only"),                # the node's own parameter
           ({"static.t_move": 0.01}, "invalid")]       # the plan breaks qd_max


def test_invalid_trajectory_changes_are_refused_and_change_nothing(tmp_path, ns):
    g = Graph(None, mode="lockstep", seed=1, namespace=ns, log_dir=tmp_path / "logs",
              overrides=["trajectory_node.type=static", "trajectory_node.static.t_hold=0.2",
                         "trajectory_node.static.q=[0.0, 0.5, 1.5707963267948966]"])
    with g, TrialRunner(g, progress=False, plots=False) as runner:
        g.start(wait=False)
        for values, words in REFUSED:
            with pytest.raises(TrialError) as err:
                runner.set_remote_params(values)
            assert err.value.code == EXIT_REFUSED and words in str(err.value), (values, err.value)
        res = runner.run_trial(TrialSpec("static", "pd", name="after"), tmp_path)
        assert res.ok
        td = load_bag(res.bag)
        dq = td.arrays["q_r9"][-1, 0:3] - [0.0, 0.5, np.pi / 2]
        assert np.max(np.abs(np.angle(np.exp(1j * dq)))) < 1e-9
