"""Homing on the plant core (rrr_control.homing, docs/method.md §5.3): 20 seeds from anywhere.

Plant -> JointKalman (no input) -> Homing.step -> Plant.step, all plant effects on. Per
seed: true start angles uniform on the whole circle (the joints are unlimited) and a
random encoder offset (PlantConfig overrides; plant.yaml's own start ranges lie just above
the sensors), the plant's seeded disturbances. Figures:

- success: ``done`` within 30 s of simulated time;
- ‖e‖ at done: what the encoders see (target: ‖e‖ < 1e-5 rad of docs/method.md §5.3, i.e. zero counts);
- true |q − home| after homing (mod 2π), per joint, max over joints and seeds: the motor
  angles (what the encoders measure) are within one count — the reading and the Z-pulse
  latch are quantised on the same 1e-5 rad grid, so zero counts leaves less than a count
  (target < 1e-5 rad) — and the link angles, which for joint 1 add the column twist still
  ringing after the last micro-steps (info; at done and at the trial start k_done + 500,
  docs/architecture.md);
- homing time, mean / max, and where it goes (phases).

Also the other load cases on 10 of the seeds (no_rod with HomingConfig.for_load), and, on
5 of the seeds, the final hold without the stick-slip logic (release and preload
off, i.e. a PID with a least integral rate), to show why it is there.
"""
from __future__ import annotations

import math
import time

import numpy as np
from bench import Row
from rrr_control.estimator import JointKalman
from rrr_control.homing import PHASES, Homing, HomingConfig
from rrr_sim.plant import Plant, PlantConfig

SEEDS = range(20)
HOME = np.array([0.0, -math.pi / 2, 0.0])
T_MAX = 30.0
LEAD = 500  # samples from done to a trial's k0 (docs/architecture.md)


def _wrap(x):
    return (np.asarray(x) + math.pi) % (2 * math.pi) - math.pi


def home_once(seed: int, cfg: HomingConfig | None = None, load: str | None = None) -> dict:
    rng = np.random.default_rng(1000 + seed)
    over = {"initial": {"q_min": [-math.pi] * 3, "q_max": [math.pi] * 3},
            "encoder": {"offset": rng.uniform(-50.0, 50.0, 3).tolist()}}
    if load:
        over["robot"] = {"load": load}
    pcfg = PlantConfig.load().with_overrides(over)
    plant = Plant(pcfg, seed=seed)
    m = plant.measure()
    kf = JointKalman(1e-3, 1e-5, 10.0, delay=2, use_input=False)
    h = Homing(cfg or HomingConfig())
    h.start()
    out = {"done": False, "phase_t": {}}
    k_done = None
    step_s = 0.0
    last = None
    for _ in range(int(T_MAX * 1000)):
        _, qd = kf.update(m.q)
        t0 = time.perf_counter()
        tau = h.step(m.k, m.q, qd, m.homing_sensor, m.z_pulse, m.z_latch)
        step_s += time.perf_counter() - t0
        if h.phase != last:
            out["phase_t"][h.phase] = m.k * 1e-3
            last = h.phase
        if h.phase == "failed":
            break
        if h.phase == "done":
            if k_done is None:
                k_done = m.k
                out.update(done=True, t=k_done * 1e-3, e=float(np.linalg.norm(h.q_r - m.q)),
                           motor=float(np.max(np.abs(_wrap(m.q_true - HOME)))),
                           link=float(np.max(np.abs(_wrap(m.q_link_true - HOME)))))
            elif m.k >= k_done + LEAD:
                out.update(link_k0=float(np.max(np.abs(_wrap(m.q_link_true - HOME)))),
                           e_k0=float(np.linalg.norm(h.q_r - m.q)))
                break
        m = plant.step(tau)
    out["step_us"] = step_s / max(m.k, 1) * 1e6
    out["phase"], out["reason"] = h.phase, h.reason
    return out


def rows() -> list[Row]:
    res = [home_once(s) for s in SEEDS]
    ok = [r for r in res if r["done"]]
    n = len(SEEDS)
    rows_ = [
        Row("homing success", len(ok), f"of {n} seeds", f">= {n}",
            "random start anywhere + encoder offset"
            + ("" if len(ok) == n else "; failed: " + "; ".join(
                r["reason"][:60] for r in res if not r["done"]))),
    ]
    if not ok:
        return rows_
    t = np.array([r["t"] for r in ok])
    durations = {p: [] for p in PHASES[1:7]}
    for r in ok:
        pt = r["phase_t"]
        for a, b in zip(PHASES[1:7], PHASES[2:8]):
            durations[a].append(pt[b] - pt[a])
    where = ", ".join(f"{p} {np.mean(v):.2f}" for p, v in durations.items())
    rows_ += [
        Row("max ‖e‖ at done", max(r["e"] for r in ok), "rad", "<= 1e-5",
            "encoder error at done (zero counts: < 1 count of 1e-5 rad)"),
        Row("max ‖e‖ at done + 0.5 s (trial start)", max(r["e_k0"] for r in ok), "rad",
            "<= 1e-5", "the done phase keeps holding"),
        Row("max true |q − home| after homing", max(r["link"] for r in ok), "rad", "",
            "q_link_true at done; joint 1 adds the column twist (its mode still rings)"),
        Row("max true |q − home| after homing, motor", max(r["motor"] for r in ok), "rad",
            "< 1e-5", "at done; encoder and Z-pulse latch share the count grid: < 1 count"),
        Row("max true |q − home| at trial start", max(r["link_k0"] for r in ok), "rad",
            "", f"q_link_true at done + {LEAD} samples (k0, docs/architecture.md)"),
        Row("homing time, mean / max", float(t.mean()), "s", "",
            f"max {t.max():.2f} s; phases mean [s]: {where}"),
        Row("homing time, max", float(t.max()), "s", "",
            "searches: up to a turn of link 1, then of links 2, 3, at 2 rad/s"),
        Row("hold_home time, mean / max", float(np.mean(durations["hold_home"])), "s", "",
            f"max {np.max(durations['hold_home']):.2f} s (move_home end -> zero counts)"),
        Row("homing step cost, mean", float(np.mean([r["step_us"] for r in ok])), "µs/sample",
            "", "Homing.step only (Python, this machine)"),
    ]
    for load in ("no_rod", "rod_payload"):
        lr = [home_once(s, HomingConfig().for_load(load), load) for s in list(SEEDS)[:10]]
        lok = [r for r in lr if r["done"]]
        note = (f"time mean {np.mean([r['t'] for r in lok]):.2f} s, motor max "
                f"{max(r['motor'] for r in lok):.1e} rad" if lok else "")
        if load == "no_rod":
            note += "; joint 3 from NO_ROD_JOINT3 (pulse mode)"
        rows_.append(Row(f"homing success, load {load}", len(lok), "of 10 seeds", ">= 10", note))
    plain = HomingConfig(release=False, preload=False)
    pr = [home_once(s, plain) for s in list(SEEDS)[:5]]
    rows_.append(Row("homing success without release/preload", sum(r["done"] for r in pr),
                     "of 5 seeds", "", "least-rate PID in hold_home: hunts around the target"
                     + "; " + (pr[0]["reason"][:70] if not pr[0]["done"] else "")))
    return rows_


if __name__ == "__main__":
    for r in rows():
        print(r)
