"""A trial bag as identification data (docs/identification.md, "Running a session"). ROS-free.

The batch-adaptive update (``rrr_ilc.identification.BatchAdaptive.update``) needs, per
sample of the trial, the reference and what the controller measured and estimated:

- q_r, qd_r, qdd_r from /q_r (what the controller tracked);
- e = q_r − q from /e (q the calibrated encoder angle);
- q_hat, qd_hat from /controller/state (the controller's Kalman estimate), so
  ed = qd_r − qd_hat;
- tau from /tau (the command of each sample).

Never the plant's truth (/sim/*): those topics are in the bag for evaluation only, and
nothing here reads them. A trial that is not complete (a sample missing or ambiguous on a
required stream) is refused with the stream and the first missing sample: an update from
a partial trial would be a different law.

The least-squares cross-check (:func:`ls_samples`) uses the same recorded samples: q from
q_r − e, its speed and acceleration by zero-phase filtering and central differences
(``rrr_ilc.identification.estimate_states``), and the torque that acted at each sample: the
command ``delay_samples`` earlier (the loop's transport delay, a known property of the
controller's configuration, ``controller_node.delay_samples``).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from rrr_bringup.analysis import load_bag
from rrr_common.protocol import Ts
from rrr_ilc.identification import IdentificationError, TrialData, estimate_states

NEEDED = ("/q_r", "/e", "/controller/state", "/tau")


def read_trial(bag: str | Path) -> TrialData:
    """The identification data of one complete trial bag (IdentificationError naming the
    stream and the first missing sample otherwise)."""
    td = load_bag(bag, topics=NEEDED)
    for base in NEEDED:
        missing = td.missing(base)
        if missing:
            raise IdentificationError(
                f"{bag}: {base} lacks {len(missing)} of {td.n} samples of the trial "
                f"(first k = {missing[0]}): the trial is incomplete, no update from it")
    q9 = td.arrays["q_r9"]
    ctrl = td.arrays["ctrl12"]
    q_r, qd_r, qdd_r = q9[:, 0:3], q9[:, 3:6], q9[:, 6:9]
    q_hat, qd_hat = ctrl[:, 0:3], ctrl[:, 3:6]
    data = TrialData(q_r=q_r.copy(), qd_r=qd_r.copy(), qdd_r=qdd_r.copy(), e=td.e.copy(),
                     ed=qd_r - qd_hat, tau=td.tau_cmd.copy(), q_hat=q_hat.copy(),
                     qd_hat=qd_hat.copy(), Ts=Ts)
    data.check()
    return data


def ls_samples(data: TrialData, delay_samples: int, cutoff_hz: float | None = None,
               skip: int = 200):
    """(Q, QD, QDD, TAU) for least squares from one trial: q = q_r − e (encoder), its
    derivatives by ``estimate_states`` (zero-phase), TAU[i] = the command that acted at
    sample i (``tau`` of sample i − delay_samples). ``skip`` samples at both ends are
    left out (filter transients)."""
    q = data.q_r - data.e
    kw = {} if cutoff_hz is None else {"cutoff_hz": cutoff_hz}
    q_f, qd, qdd = estimate_states(q, data.Ts, **kw)
    d = int(delay_samples)
    n = q.shape[0]
    lo, hi = max(skip, d), n - skip
    if hi <= lo:
        raise IdentificationError(f"trial of {n} samples is too short for least squares "
                                  f"(skip {skip} at both ends, delay {d})")
    idx = np.arange(lo, hi)
    return q_f[idx], qd[idx], qdd[idx], data.tau[idx - d]
