"""Offline references of the main job: CSV layout, and the default trials fit the motors."""
import csv

import numpy as np
import pytest

from rrr_bringup import offline
from rrr_kinematics import forward, load_description
from rrr_kinematics.description import LOAD_CASES
from rrr_trajectory import make_plan


@pytest.mark.parametrize("kind", ["writing", "circle"])
@pytest.mark.parametrize("load", LOAD_CASES)
def test_default_trials_fit_the_torque_limits(kind, load):
    """docs/method.md §4.1: gravity and the default trials' peak torques fit the 60/30/15 N·m motors."""
    ref = offline.reference_table(make_plan({"type": kind}))
    tau = offline.model_torques(ref["Q"], load)
    peak = np.max(np.abs(tau), axis=0)
    assert np.all(peak < 0.8 * load_description().tau_max), peak


def test_run_writes_consistent_csv(tmp_path):
    s = offline.run({"type": "circle", "circle": {"n_circles": 1}}, tmp_path, "circle", "rod")
    with open(tmp_path / "reference.csv") as f:
        rows = list(csv.reader(f))
    head, data = rows[0], np.array(rows[1:], dtype=float)
    assert head[:4] == ["t", "x", "y", "z"] and head[-1] == "tau3"
    assert len(data) == s["samples"]
    np.testing.assert_allclose(np.diff(data[:, 0]), 1e-3, atol=1e-9)
    # after the joint-space move (tip held there) the joint columns reproduce the tip
    # columns through the forward kinematics
    tip_space = data[:, 0] >= 0.5
    q = data[tip_space, head.index("q1"):head.index("q3") + 1]
    np.testing.assert_allclose(forward(q), data[tip_space, 1:4], atol=1e-9)
    for f in s["files"]:
        assert f.exists() and f.stat().st_size > 0
