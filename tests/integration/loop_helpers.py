"""Run the plant node and the test PD node in lock-step and collect what happened."""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rrr_common import topics as T
from rrr_common.msgs import stamp_to_k
from rrr_common.testing.recorder import Recorder

def graph_processes(ns: str) -> dict[int, list[str]]:
    """PID -> command line (decoded) of the processes started with ``__ns:=<ns>`` (the
    nodes of a graph in namespace ``ns``), this process excluded."""
    out = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit() or int(d.name) == os.getpid():
            continue
        try:
            cmd = (d / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if f"__ns:={ns}".encode() in cmd:
            out[int(d.name)] = [c.decode(errors="replace") for c in cmd]
    return out


RECORDED = (T.JOINT_STATES, T.JOINT_STATES_TRUE, T.HOMING_SENSORS, T.PLANT_STATUS)


@dataclass
class Run:
    status: dict
    plant_log: str
    pd_log: str
    ks: dict = field(default_factory=dict)        # topic -> received sample indices (raw)
    q: np.ndarray | None = None                   # (N+1, 3) encoder angle, by k
    qd_enc: np.ndarray | None = None              # (N+1, 3) JointState velocity
    effort: np.ndarray | None = None              # (N+1, 3) applied torque
    q_true: np.ndarray | None = None
    qd_true: np.ndarray | None = None
    pd: dict | None = None                        # the PD node's record, first entry per k


def _by_k(msgs, n_samples: int, fields=("position", "velocity", "effort")):
    """Arrays (N+1, 3) indexed by k from JointState messages (first copy of each k)."""
    out = {f: np.full((n_samples + 1, 3), np.nan) for f in fields}
    seen = np.zeros(n_samples + 1, dtype=bool)
    ks = []
    for m in msgs:
        k = stamp_to_k(m.header.stamp)
        ks.append(k)
        if 0 <= k <= n_samples and not seen[k]:
            seen[k] = True
            for f in fields:
                out[f][k] = np.asarray(getattr(m, f))
    return out, ks, seen


def first_per_k(rec: dict) -> dict:
    """The PD record with one entry per k (sample 0 may be answered more than once)."""
    k = rec["k"]
    _, idx = np.unique(k, return_index=True)
    return {key: v[idx] for key, v in rec.items()}


def closed_loop(nodes, n_samples: int = 2000, plant: dict | None = None,
                pd: dict | None = None, timeout: float = 60.0) -> Run:
    """Recorder first, then the plant (it republishes sample 0 until a controller answers),
    then — once the recorder has matched the plant's topics — the PD node; wait for the
    plant to finish max_samples, stop the PD node (it writes its record)."""
    # a long command_timeout: on a loaded machine a stall must not turn into a timeout
    # (zero torque) that would change the trajectory; tests of timeouts pass their own
    plant_params = {"max_samples": n_samples, "seed": 0, "command_timeout": 5.0,
                    **(plant or {})}
    record = nodes.dir / "pd_record.npz"
    pd_params = {"record": str(record), **(pd or {})}
    with Recorder(list(RECORDED), namespace=nodes.ns) as rec:
        p = nodes.start("plant_node", plant_params)
        assert rec.wait_for_publishers(timeout=30), \
            f"recorder never matched the plant's topics; plant log:\n{p.log()[-2000:]}"
        c = nodes.start("pd_test_node", pd_params)
        rc = p.wait(timeout=timeout)
        assert rc == 0, f"plant_node exit code {rc}:\n{p.log()[-3000:]}"
        rc_pd = c.stop(grace=20.0)  # generous: a loaded machine can be slow to tear down
        assert rc_pd == 0, f"pd_test_node exit code {rc_pd}:\n{c.log()[-3000:]}"
    status = p.status()
    assert status is not None, f"no final status in the plant log:\n{p.log()[-3000:]}"
    run = Run(status=status, plant_log=p.log(), pd_log=c.log())
    js, run.ks["js"], seen_js = _by_k(rec.messages(T.JOINT_STATES), n_samples)
    tr, run.ks["true"], seen_true = _by_k(rec.messages(T.JOINT_STATES_TRUE), n_samples)
    run.ks["homing"] = [int(m.data[0]) for m in rec.messages(T.HOMING_SENSORS)]
    run.q, run.qd_enc, run.effort = js["position"], js["velocity"], js["effort"]
    run.q_true, run.qd_true = tr["position"], tr["velocity"]
    missing = {name: int((~s).sum()) for name, s in (("joint_states", seen_js),
                                                     ("joint_states_true", seen_true))}
    assert not any(missing.values()), f"recorder missed samples: {missing}"
    assert set(run.ks["homing"]) == set(range(n_samples + 1)), "homing_sensors incomplete"
    if record.exists():
        with np.load(record) as z:
            run.pd = first_per_k({key: z[key] for key in z.files})
    return run
