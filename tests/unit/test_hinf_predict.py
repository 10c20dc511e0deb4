"""rrr_control.hinf.predict against time-domain simulations of the discrete loop: the same
acceleration disturbance through the loop with the PD and with the H∞ controller; the error
predicted from the PD run must be the H∞ run's (docs/hinf.md, "Tuning for the task")."""
import numpy as np
import pytest

from rrr_control.hinf.config import load_controllers
from rrr_control.hinf.metrics import pd_controller
from rrr_control.hinf.model import discrete_plant
from rrr_control.hinf.predict import predict_error, rms

ct = pytest.importorskip("control")


def _ss(c):
    A, B, C, D = c[:4]
    return ct.ss(A, np.reshape(B, (-1, 1)), np.reshape(C, (1, -1)), [[D]], 0.001)


def _disturbance(n, seed):
    """A smooth acceleration disturbance of a trial from rest to rest: low-passed noise
    (like inertia and friction errors along a path, mostly below ~5 Hz), windowed to zero at
    both ends, then 2 s of rest so the loops settle within the record."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 1e-3
    d = np.zeros(n + 2000)
    for f in np.linspace(0.2, 6.0, 30):
        d[:n] += rng.normal() / (1 + f) * np.sin(2 * np.pi * f * t + rng.uniform(0, 2 * np.pi))
    d[:n] *= np.sin(np.pi * t / t[-1]) ** 2
    return d


def _error(P, K, d):
    """e = r - q with r = 0 and the disturbance at the plant input: e = -P S d."""
    G = -ct.feedback(P, K, -1)             # d -> e = -q
    return ct.forced_response(G, U=d).outputs.ravel()


@pytest.mark.parametrize("joint", [1, 2])
@pytest.mark.parametrize("seed", [0, 1])
def test_prediction_from_the_pd_run_is_the_hinf_run(joint, seed):
    P = discrete_plant(joint)
    pd, hi = pd_controller(), _ss(load_controllers()[joint - 1])
    d = _disturbance(8000, seed)
    e_pd, e_hi = _error(P, pd, d), _error(P, hi, d)
    got = predict_error(e_pd, P, pd, hi)
    # the two runs differ (else the test could not fail)
    assert np.max(np.abs(e_hi - e_pd)) > 0.1 * np.max(np.abs(e_hi))
    assert np.max(np.abs(got - e_hi)) < 1e-3 * np.max(np.abs(e_hi)) + 1e-12
    assert abs(rms(got) / rms(e_hi) - 1.0) < 1e-3


def test_same_controller_predicts_the_record_itself_and_bad_input_is_named():
    P = discrete_plant(3)
    e = _error(P, pd_controller(), _disturbance(3000, 2))
    assert np.allclose(predict_error(e, P, pd_controller(), pd_controller()), e, atol=1e-12)
    e[17] = np.nan
    with pytest.raises(ValueError, match="sample 17"):
        predict_error(e, P, pd_controller(), pd_controller())
    with pytest.raises(ValueError, match="1-D"):
        predict_error(np.zeros((3, 2)), P, pd_controller(), pd_controller())


def test_cli_predict_refuses_a_folder_that_is_not_a_trial(tmp_path, capsys):
    from rrr_bringup import hinf_design

    with pytest.raises(SystemExit) as ex:
        hinf_design.main(["--predict", str(tmp_path), "--out", str(tmp_path / "h.yaml")])
    assert ex.value.code == 2
    assert "not a trial folder" in capsys.readouterr().err
