"""The main job (``./run``): the simulated RRR stack with the default configuration.

Stage 1 of the job: the default writing task and circle through the inverse
kinematics and the model's inverse dynamics, written to out/ as CSV and plots.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from rrr_bringup import offline
from rrr_trajectory import TrajectoryError


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="./run", description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out", help="output folder (default: out/)")
    ap.add_argument("--text", help="text of the writing task (default: config)")
    ap.add_argument("--load", choices=offline.LOAD_CASES, default="rod",
                    help="load case of link 3 (default: rod)")
    args = ap.parse_args(argv)
    out = Path(args.out)
    print(f"[demo] writing task and circle references -> {out}/references/", flush=True)
    for kind in ("writing", "circle"):
        cfg = {"type": kind}
        if kind == "writing" and args.text is not None:
            cfg["writing"] = {"text": args.text}
        try:
            s = offline.run(cfg, out / "references" / kind, kind, args.load)
        except (TrajectoryError, ValueError) as exc:
            print(f"[demo] {kind}: {exc}", file=sys.stderr)
            return 2
        print(f"[demo] {kind:8s} {s['duration']:6.3f} s  peak tip speed {s['peak_tip_speed']:.3f} m/s  "
              f"peak |tau| {np.array2string(s['peak_tau'], precision=2)} N·m (limits {s['tau_max']})")
        for f in s["files"]:
            print(f"[demo]   {f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
