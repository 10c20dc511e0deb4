"""rrr_ilc.session (docs/identification.md, "Session folder"): layout, atomic manifest,
estimates readable by the controller's loader, resume, refusal of another config."""
from __future__ import annotations

import json
import os

import numpy as np
import pytest
from rrr_control.computed_torque import load_model_params
from rrr_ilc.session import Session, SessionError
from rrr_kinematics.regressor import BaseRegressor

CONFIG = {"load": "rod", "Kp": np.array([200.0, 200.0, 200.0]), "Kd": [23.6, 18.8, 11.9],
          "beta": 20.0, "a": 0.05, "K_r": {"gamma": 6.38}, "trajectory": "exciting.yaml"}


@pytest.fixture(scope="module")
def reg():
    return BaseRegressor()


def test_new_session_layout_and_manifest(tmp_path, reg):
    folder = tmp_path / "s" / "rod"
    s = Session(folder, CONFIG)
    man = json.loads((folder / "manifest.json").read_text())
    assert man["config"]["Kp"] == [200.0, 200.0, 200.0] and man["config"]["load"] == "rod"
    assert man["trials"] == []
    d = s.trial_dir(1)
    assert d == folder / "trial_001" and d.is_dir()
    p = reg.base_params() * np.linspace(0.9, 1.1, reg.m)   # a physically possible model
    path = s.save_estimate(1, p, reg, note="after trial 1")
    assert path == folder / "p_001.yaml"
    assert np.array_equal(load_model_params(reg, path), p)       # the controller reads it
    s.add_figure(1, folder / "trial_001" / "params.png")
    man = json.loads((folder / "manifest.json").read_text())
    (t,) = man["trials"]
    assert t["n"] == 1 and t["folder"] == "trial_001" and t["status"] == "ok"
    assert t["p_file"] == "p_001.yaml" and t["figures"] == ["trial_001/params.png"]
    assert list(t["p"]) == list(reg.names) and t["p"][reg.names[3]] == p[3]
    assert not [f for f in os.listdir(folder) if f.endswith(".tmp")]   # no temporary left


def test_resume_gives_last_good_estimate_and_next_trial(tmp_path, reg):
    s = Session(tmp_path, CONFIG)
    assert s.resume(reg) == (None, 1)
    p0, p1, p2 = (np.full(reg.m, v) for v in (0.0, 1.0, 2.0))
    s.save_estimate(0, p0, reg, "initial")
    assert not (tmp_path / "trial_000").exists()
    for n, p in ((1, p1), (2, p2)):
        s.trial_dir(n)
        s.save_estimate(n, p, reg)
    s.trial_dir(3)
    s.set_status(3, "failed", "trial 3: parameter 'fc1' would be 1e6, beyond its bound")
    again = Session(tmp_path, CONFIG)                 # a new process continues the folder
    p, n = again.resume(reg)
    assert np.array_equal(p, p2) and n == 4
    p, n = Session(tmp_path).resume()                  # config None: the stored one
    assert np.array_equal(p, p2) and n == 4
    assert again.trials[-1]["status"] == "failed" and "fc1" in again.trials[-1]["note"]
    again.trial_dir(4)                                 # interrupted: left pending
    p, n = Session(tmp_path, CONFIG).resume(reg)
    assert np.array_equal(p, p2) and n == 5
    t4 = Session(tmp_path).trials[-1]
    assert t4["n"] == 4 and t4["status"] == "failed" and "interrupted" in t4["note"]


def test_resume_with_another_config_is_refused_naming_the_key(tmp_path):
    Session(tmp_path, CONFIG)
    other = dict(CONFIG, Kd=[23.6, 18.8, 12.0])
    with pytest.raises(SessionError, match=r"key 'Kd' is \[23.6, 18.8, 11.9\] there, "
                                           r"\[23.6, 18.8, 12.0\] now"):
        Session(tmp_path, other)
    with pytest.raises(SessionError, match=r"key 'K_r.gamma'"):
        Session(tmp_path, dict(CONFIG, K_r={"gamma": 3.0}))
    with pytest.raises(SessionError, match=r"key 'extra' is '<absent>' there"):
        Session(tmp_path, dict(CONFIG, extra=1))


def test_manifest_write_is_atomic(tmp_path, reg, monkeypatch):
    """A crash while writing leaves the previous manifest intact (os.replace is the commit)."""
    s = Session(tmp_path, CONFIG)
    s.save_estimate(1, np.zeros(reg.m), reg)
    before = (tmp_path / "manifest.json").read_text()

    def crash(src, dst):
        raise OSError("disk full")
    monkeypatch.setattr(os, "replace", crash)
    with pytest.raises(OSError):
        s.save_estimate(2, np.ones(reg.m), reg)
    assert (tmp_path / "manifest.json").read_text() == before
    monkeypatch.undo()
    assert Session(tmp_path, CONFIG).resume(reg)[1] == 2


def test_bad_input(tmp_path, reg):
    s = Session(tmp_path, CONFIG)
    with pytest.raises(SessionError, match="numbered from 1"):
        s.trial_dir(0)
    with pytest.raises(SessionError, match="status must be one of"):
        s.set_status(1, "done")
    bad = np.zeros(reg.m)
    bad[2] = np.nan
    with pytest.raises(SessionError, match="finite values"):
        s.save_estimate(1, bad, reg)
    with pytest.raises(SessionError, match="not JSON data"):
        Session(tmp_path / "x", {"f": object()})
    (tmp_path / "y").mkdir()
    (tmp_path / "y" / "manifest.json").write_text("{not json")
    with pytest.raises(SessionError, match="not a readable manifest"):
        Session(tmp_path / "y")
