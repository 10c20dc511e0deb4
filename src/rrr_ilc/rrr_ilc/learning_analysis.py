"""Analysis of learning sessions and repeated trials (docs/learning.md). ROS-free.

- :func:`rms_table`: RMS per trial and joint (or tip axis);
- :func:`spectra`: auto power spectral densities of error signals (scipy.signal.welch,
  Hann windows of 1 s, half overlap), per joint;
- :func:`decompose`: the reproducible / non-reproducible split of K repeated trials
  without learning (the source's analysis): e_rep = the mean over the trials, e_nrep,i =
  e_i − e_rep. The RMS of e_nrep,i over all trials, scaled by sqrt(K / (K − 1)) (the mean
  of K trials removed 1/K of each one's own random part), estimates the RMS of one trial's
  non-reproducible error: the floor that learning, which only sees what repeats, cannot go
  below.
"""
from __future__ import annotations

import numpy as np
import scipy.signal


def rms_table(signals) -> np.ndarray:
    """RMS per trial and column: signals is a list of (n_i, m) arrays -> (trials, m)."""
    return np.array([np.sqrt(np.mean(np.asarray(s, float) ** 2, axis=0)) for s in signals])


def spectra(x, fs: float = 1000.0, seconds: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """(f_hz, psd (nf, m)) of x (n, m) [unit²/Hz]: Welch, Hann, ``seconds`` per segment."""
    x = np.asarray(x, float)
    nper = min(int(seconds * fs), x.shape[0])
    f, p = scipy.signal.welch(x, fs=fs, nperseg=nper, axis=0)
    return f, p


def decompose(trials) -> dict:
    """Reproducible / non-reproducible split of K >= 2 equal-length trials (module doc).
    Returns e_rep (n, m), e_nrep (K, n, m), rms_rep (m,), rms_nrep (m,) (the floor of one
    trial), and the per-trial RMS (K, m)."""
    E = np.asarray([np.asarray(t, float) for t in trials])
    if E.ndim != 3 or E.shape[0] < 2:
        raise ValueError(f"decompose needs K >= 2 trials of equal shape (n, m); got {E.shape}")
    K = E.shape[0]
    rep = E.mean(axis=0)
    nrep = E - rep
    rms_nrep = np.sqrt(np.mean(nrep**2, axis=(0, 1)) * K / (K - 1))
    return {"e_rep": rep, "e_nrep": nrep, "rms_rep": np.sqrt(np.mean(rep**2, axis=0)),
            "rms_nrep": rms_nrep, "rms_trials": rms_table(list(E)), "K": K}
