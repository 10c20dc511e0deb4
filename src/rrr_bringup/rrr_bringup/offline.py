"""Offline look at a trial's references: tip path, joint references, model torques.

Builds the plan from the trajectory config (docs/method.md §3), runs it through the inverse
kinematics at 1 kHz and the identified-model inverse dynamics (docs/method.md §4.1), and writes
a CSV and plots to an output folder. Used by the main job and usable on its own:
``rrr-offline --type circle --out out/circle``.
"""
from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import numpy as np

from rrr_kinematics import load_description
from rrr_common.protocol import LOAD_CASES
from rrr_trajectory import TrajectoryError, make_plan


def reference_table(plan) -> dict[str, np.ndarray]:
    """t, tip reference (N, 9) and joint reference (N, 9) of a plan at 1 kHz."""
    t = plan.times()
    return {"t": t, "X": plan.tip(t), "Q": plan.joint_reference(t)}


def model_torques(Q: np.ndarray, load: str) -> np.ndarray:
    """Inverse-dynamics torques (N, 3) of the joint reference for a load case."""
    from rrr_kinematics.dynamics import Dynamics  # pinocchio: only when needed

    dyn = Dynamics(load=load)
    return dyn.inverse_dynamics_batch(Q[:, 0:3], Q[:, 3:6], Q[:, 6:9])


def write_csv(path: Path, ref: dict, tau: np.ndarray) -> None:
    head = ["t", "x", "y", "z", "xd", "yd", "zd", "xdd", "ydd", "zdd",
            "q1", "q2", "q3", "qd1", "qd2", "qd3", "qdd1", "qdd2", "qdd3",
            "tau1", "tau2", "tau3"]
    data = np.column_stack([ref["t"], ref["X"], ref["Q"], tau])
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(head)
        w.writerows(np.round(data, 12).tolist())


def plot_references(out: Path, ref: dict, tau: np.ndarray, title: str, tau_max) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t, X, Q = ref["t"], ref["X"], ref["Q"]
    files = []
    fig, ax = plt.subplots(figsize=(9, 4))
    ax.plot(X[:, 0], X[:, 2], lw=1.2)
    ax.plot(X[0, 0], X[0, 2], "go", label="start/end")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("z [m]")
    ax.set_title(f"{title}: tip path in the plane y = {X[-1, 1]:.3f} m")
    ax.legend(loc="best")
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    files.append(out / "tip_path.png")
    fig.savefig(files[-1], dpi=120)
    plt.close(fig)

    fig, axs = plt.subplots(4, 1, figsize=(10, 10), sharex=True)
    labels = [("q", "[rad]", 0), ("qd", "[rad/s]", 3), ("qdd", "[rad/s²]", 6)]
    for ax, (name, unit, c) in zip(axs, labels):
        for j in range(3):
            ax.plot(t, Q[:, c + j], lw=1, label=f"{name}{j + 1}")
        ax.set_ylabel(f"{name} {unit}")
        ax.legend(loc="upper right", ncol=3, fontsize=8)
        ax.grid(True, alpha=0.3)
    for j in range(3):
        axs[3].plot(t, tau[:, j], lw=1, label=f"tau{j + 1} (limit ±{tau_max[j]:g})")
    axs[3].set_ylabel("tau [N·m]")
    axs[3].legend(loc="upper right", ncol=3, fontsize=8)
    axs[3].grid(True, alpha=0.3)
    axs[3].set_xlabel("t [s]")
    axs[0].set_title(f"{title}: joint references (IK at 1 kHz) and model torques")
    fig.tight_layout()
    files.append(out / "joint_reference.png")
    fig.savefig(files[-1], dpi=120)
    plt.close(fig)
    return files


def run(cfg: dict, out: Path, title: str, load: str) -> dict:
    """Plan, IK, torques, CSV and plots for one trajectory config; returns a summary."""
    out.mkdir(parents=True, exist_ok=True)
    plan = make_plan(cfg)
    ref = reference_table(plan)
    desc = load_description(load=load)
    tau = model_torques(ref["Q"], load)
    write_csv(out / "reference.csv", ref, tau)
    plots = plot_references(out, ref, tau, title, desc.tau_max)
    peak = np.max(np.abs(tau), axis=0)
    return {"duration": plan.duration, "samples": len(ref["t"]),
            "peak_tau": peak, "tau_max": desc.tau_max,
            "peak_tip_speed": float(np.max(np.linalg.norm(ref["X"][:, 3:6], axis=1))),
            "files": [out / "reference.csv", *plots]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--type", choices=["writing", "circle"], default="writing")
    ap.add_argument("--text", help="text of the writing task (default from config)")
    ap.add_argument("--load", choices=LOAD_CASES, default="rod")
    ap.add_argument("--out", default="out/offline")
    args = ap.parse_args(argv)
    cfg = {"type": args.type}
    if args.text is not None:
        cfg["writing"] = {"text": args.text}
    try:
        s = run(cfg, Path(args.out), args.type, args.load)
    except (TrajectoryError, ValueError) as exc:
        print(f"rrr-offline: {exc}", file=sys.stderr)
        return 2
    print(f"{args.type}: {s['duration']:.3f} s, {s['samples']} samples, peak tip speed "
          f"{s['peak_tip_speed']:.3f} m/s, peak |tau| {np.round(s['peak_tau'], 2)} N·m "
          f"(limits {s['tau_max']})")
    for f in s["files"]:
        print(f"  wrote {f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
