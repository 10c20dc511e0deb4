"""rrr-identify over the real node graph (DDS on localhost, lock-step), docs/identification.md.

- a session of one trial, then ``--resume`` for the second: each trial homed, recorded to
  its own bag, the estimate after each trial saved; the second trial's feedforward is the
  one of the first estimate (its /tau_ff is in the bag with the trial's k0), and re-running
  the update on the stored bag gives the stored estimate bit for bit (a session is
  reproducible from its folder alone); the better feedforward cuts the tracking error;
- an exciting trajectory that violates a limit is refused before the first trial (exit 2,
  the reason named, no trial folder);
- a folder that holds a session is not overwritten without --resume.

The trials run the packaged exciting trajectory (13.1 s with the shorter move and rests); validation is left out here
(--no-validate: it is the writing task three times, measured by bench/run instead).
"""
from __future__ import annotations

import json

import numpy as np
import yaml

from rrr_ilc.cli import identify
from rrr_bringup.analysis import load_bag
from rrr_bringup.graph import Graph
from rrr_ilc.identify_config import IdentifyConfig
from rrr_ilc.identify_data import read_trial
from rrr_bringup.trial_plan import trajectory_params
from rrr_control.computed_torque import load_model_params
from rrr_kinematics.regressor import BaseRegressor


# a shorter move from home and rests (13.1 s a trial instead of 16; the series is the same)
SHORT = ["trajectory_node.exciting.t_move=2.5", "trajectory_node.exciting.t_rest=0.3"]


def _args(out, ns, *extra):
    return ["--load", "rod", "--out", str(out), "--namespace", ns, "--no-validate", "--quiet",
            "--seed", "3", *[a for o in SHORT for a in ("--set", o)], *extra]


def test_session_resume_and_reproducible_update(tmp_path, ns, capsys):
    out = tmp_path / "id"
    assert identify.main(_args(out, ns, "--trials", "1")) == 0
    sess = out / "rod"
    man = json.loads((sess / "manifest.json").read_text())
    assert [t["n"] for t in man["trials"]] == [1] and man["trials"][0]["status"] == "ok"
    assert (sess / "trial_001" / "bag" / "metadata.yaml").exists()
    # a folder with a session is refused without --resume (nothing run, nothing changed)
    assert identify.main(_args(out, ns, "--trials", "2")) == 2
    assert "--resume" in capsys.readouterr().err
    assert identify.main(_args(out, ns, "--trials", "2", "--resume")) == 0
    man = json.loads((sess / "manifest.json").read_text())
    assert [(t["n"], t["status"]) for t in man["trials"]] == [(1, "ok"), (2, "ok")]

    reg = BaseRegressor(load="rod")
    p1 = load_model_params(reg, sess / "p_001.yaml")
    p2 = load_model_params(reg, sess / "p_002.yaml")
    # the update from the stored bag alone reproduces the stored estimate bit for bit
    g = Graph(None, mode="lockstep", seed=3, namespace=ns,
              overrides=["trajectory_node.type=exciting", "plant_node.load=rod",
                         "controller_node.load=rod", *SHORT])
    _, Q, QD, QDD = identify._plan_reference(trajectory_params(g))
    _, law, _, _, _ = identify.law_and_gains(g, "rod", IdentifyConfig.load(), Q, QD, QDD)
    d2 = read_trial(sess / "trial_002" / "bag")
    np.testing.assert_array_equal(law.update(p1, d2, trial=2), p2)
    # trial 2 ran with the feedforward of p_001, keyed by its k0: it is in its bag
    td = load_bag(sess / "trial_002" / "bag", topics=("/tau_ff",))
    assert td.counts.get("/tau_ff") == 1, td.counts
    # p_0 = 0: trial 1 ran on PD alone (errors of 0.1 rad, where s(e) saturates); the first
    # estimate's feedforward cuts the error (measured: to about half; 0.75 leaves a margin
    # for the nonlinear first step, and fails if the update does not help)
    d1 = read_trial(sess / "trial_001" / "bag")
    rms1, rms2 = (np.sqrt(np.mean(d.e ** 2)) for d in (d1, d2))
    assert rms2 < 0.75 * rms1, (rms1, rms2)
    assert np.max(np.abs(d2.tau - d1.tau)) > 0.1   # (a different feedforward was applied)


def test_violating_trajectory_refused_before_any_trial(tmp_path, ns, capsys):
    from rrr_trajectory.exciting import default_path
    doc = yaml.safe_load(default_path().read_text())
    doc["a"] = (3.0 * np.asarray(doc["a"])).tolist()    # 3x faster: beyond qd_max
    doc["b"] = (3.0 * np.asarray(doc["b"])).tolist()
    path = tmp_path / "fast.yaml"
    path.write_text(yaml.safe_dump(doc))
    out = tmp_path / "id"
    code = identify.main(_args(out, ns, "--trials", "1", "--set",
                               f"trajectory_node.exciting.file={path}"))
    err = capsys.readouterr().err
    assert code == 2, err
    assert "violates its limits" in err and "joint" in err, err
    assert not (out / "rod" / "trial_001").exists()
