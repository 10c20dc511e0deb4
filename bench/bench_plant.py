"""Cost of the simulated plant per 1 ms sample (rrr_sim.plant, docs/method.md §7).

A PD-like torque sequence (precomputed, so only the plant is timed) moves all joints with
reversals, sticking and Z-pulse crossings. Best of several repetitions (shared machine).
"""
from __future__ import annotations

import time

import numpy as np
from bench import Row
from rrr_sim.plant import Plant, PlantConfig
from rrr_sim.plant_config import EFFECTS

N = 3000
REPEATS = 5
TARGET_US = 25.0   # [µs] plant step with every effect on (issue #13)


def _torques(n: int) -> list[np.ndarray]:
    t = np.arange(n) * 1e-3
    tau = np.stack([4.0 * np.sin(2 * np.pi * 0.8 * t),
                    0.8 + 2.5 * np.sin(2 * np.pi * 1.1 * t),
                    0.4 * np.sin(2 * np.pi * 1.7 * t)], axis=1)
    return [row.copy() for row in tau]


def _time_per_sample(cfg: PlantConfig) -> float:
    plant = Plant(cfg, seed=0)
    taus = _torques(N)
    best = float("inf")
    for _ in range(REPEATS):
        plant.reset(seed=0)
        t0 = time.perf_counter()
        for tau in taus:
            plant.step(tau)
        best = min(best, (time.perf_counter() - t0) / N)
    return best * 1e6


def rows() -> list[Row]:
    on = PlantConfig.load()
    off = PlantConfig.from_dict({"effects": {name: False for name in EFFECTS}})
    no_cog = on.with_overrides({"effects": {"cogging": False}})
    us_on = _time_per_sample(on)
    us_off = _time_per_sample(off)
    us_no_cog = _time_per_sample(no_cog)
    Ts_us = on.Ts * 1e6
    note = f"{on.integration.method}, {on.integration.substeps} substep(s)/sample"
    return [
        Row("plant step, all effects on", us_on, "µs/sample", f"<= {TARGET_US:g}", note),
        Row("plant step, all effects on but cogging", us_no_cog, "µs/sample", "",
            "the ripple costs the difference (4 RK stages x 9 harmonics)"),
        Row("plant step, all effects off", us_off, "µs/sample", "", "rigid ABA + RK4 only"),
        Row("plant real-time factor, all effects on", Ts_us / us_on, "x", "",
            "simulated time / wall time"),
    ]


if __name__ == "__main__":
    for r in rows():
        print(r)
