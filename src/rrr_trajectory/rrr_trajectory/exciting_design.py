"""rrr-exciting-design: optimise the exciting trajectory of identification and write its YAML
(docs/exciting_trajectory.md, docs/method.md §4.4).

    rrr-exciting-design [--seed S] [--harmonics N] [--starts K] [--maxiter M]
                        [--out PATH | --write-packaged] [--check [--quick]]

Optimises (``rrr_trajectory.exciting.optimise``: seeded multi-start SLSQP), checks the
result on a 1 kHz grid (``check_limits``, with the move from robot.yaml's home) and
writes the YAML to ``--out`` (default out/exciting.yaml; then copy it to the packaged
file, which the message names) or, with ``--write-packaged``, over the packaged
config/exciting.yaml. Progress goes to stderr, the summary to stdout.

``--check`` writes nothing. It validates the stored file: its limits on the 1 kHz grid
(and the move from home), its achieved figures recomputed from its coefficients with its
stored criterion settings (condition number, worst relative deviation, objective: each
must equal the stored one to ``COND_RTOL``), and (unless ``--quick``) re-derives the
design with the stored settings and compares the achieved objectives: 10^objective of
the re-derived one may not be better than the stored one by more than ``REDERIVE_RTOL``
(a round-off difference between machines may send a local search elsewhere, so the
coefficients are not compared).

Exit codes: 0 ok; 1 the optimiser found no trajectory within the limits; 2 bad arguments
or an unreadable file; 3 ``--check`` found a difference or a broken limit.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from rrr_kinematics.description import load_description

from . import exciting as ex
from .errors import TrajectoryError
from .plan import load_config

COND_RTOL = 1e-6      # stored vs recomputed figures (same coefficients, same grid)
REDERIVE_RTOL = 0.05  # a re-derivation may beat the stored 10^objective by at most 5 %


def _say(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def default_t_move() -> float:
    """[s] the plan's move home -> q(0), from the packaged trajectory.yaml (its one home)."""
    return float(load_config().get("exciting", {}).get("t_move", 4.0))


def design(seed: int, harmonics: int, starts: int, maxiter: int, n_grid: int = 250,
           t_move: float | None = None, unmodelled_fraction: float = ex.UNMODELLED_FRACTION,
           load: str = ex.CRITERION_LOAD, cond_weight: float = ex.COND_WEIGHT
           ) -> tuple[ex.ExcitingTrajectory, dict, list[str]]:
    """Optimise; return the trajectory, the YAML metadata and its 1 kHz problems."""
    lim = ex.ExcitingLimits()
    t_move = default_t_move() if t_move is None else t_move
    home = load_description().home
    _say(f"rrr-exciting-design: {harmonics} harmonics, seed {seed}, {starts} starts x "
         f"<= {maxiter} SLSQP iterations, grid {n_grid} samples per period")
    res = ex.optimise(harmonics, seed=seed, n_starts=starts, maxiter=maxiter, n_grid=n_grid,
                      limits=lim, q_home=home, t_move=t_move,
                      unmodelled_fraction=unmodelled_fraction, load=load,
                      cond_weight=cond_weight, progress=_say)
    traj = res.traj
    figures = ex.design_figures(traj, n_grid, lim, unmodelled_fraction, load, cond_weight)
    problems = ex.check_limits(traj, lim, q_home=home, t_move=t_move)
    t = np.arange(int(round(traj.period / 1e-3)) + 1) * 1e-3
    Q, QD, QDD = traj.sample(t)
    W = ex.stack(Q, QD, QDD).reshape(len(t), 3, -1)
    tau_peak = {ld: np.abs(W @ p).max(axis=0).round(3).tolist()
                for ld, p in ex.nominal_params(lim.loads).items()}
    P = ex.default_kinematics().forward(Q)
    meta = {
        "limits": lim.as_dict(),
        "design": {"seed": seed, "n_starts": starts, "maxiter": maxiter, "n_grid": n_grid,
                   "optimiser": "scipy.optimize.minimize SLSQP, log10 of the 8-norm of the "
                                "relative deviations + cond_weight log10 cond, constraints on "
                                "the grid, forward-difference Jacobians",
                   "criterion": "log10 rel_std_max + cond_weight log10 cond",
                   "unmodelled_fraction": unmodelled_fraction,
                   "sigma_tau": [round(unmodelled_fraction * v, 9) for v in lim.tau_max],
                   "criterion_load": load, "cond_weight": cond_weight,
                   "coulomb_smoothing": 0.05, "grid_margin": 0.97,
                   "workspace_margin": ex.WORKSPACE_MARGIN, "t_move": t_move,
                   "q_home": [float(v) for v in home], "seconds": round(res.seconds, 1)},
        "achieved": {"objective": figures["objective"], "objective_start": res.objective_start,
                     "rel_std_max": figures["rel_std_max"],
                     "rel_std_worst": figures["rel_std_worst"],
                     "rel_std_max_start": res.rel_std_max_start,
                     "rel_std": figures["rel_std"],
                     "cond": figures["cond"], "cond_information": figures["cond_information"],
                     "cond_unscaled": figures["cond_unscaled"], "scaling": ex.SCALING,
                     "n_grid": n_grid, "cond_start": res.cond_start,
                     "qd_peak": np.abs(QD).max(axis=0).round(4).tolist(),
                     "qdd_peak": np.abs(QDD).max(axis=0).round(4).tolist(),
                     "tau_peak": tau_peak, "z_min_reached": round(float(P[:, 2].min()), 4),
                     "q_start": [float(v) for v in traj.start()]},
    }
    return traj, meta, problems


def check(path: Path | None, quick: bool) -> int:
    try:
        stored = ex.load_exciting(path)
    except TrajectoryError as exc:
        print(f"rrr-exciting-design: {exc}", file=sys.stderr)
        return 2
    where = path or ex.default_path()
    d, a = stored.meta.get("design", {}), stored.meta.get("achieved", {})
    bad = []
    lim = ex.limits_of(stored)
    home = d.get("q_home", load_description().home)
    t_move = float(d.get("t_move", default_t_move()))
    problems = ex.check_limits(stored, lim, q_home=home, t_move=t_move)
    bad += problems
    n_grid = int(a.get("n_grid", d.get("n_grid", 250)))
    crit = dict(fraction=float(d.get("unmodelled_fraction", ex.UNMODELLED_FRACTION)),
                load=str(d.get("criterion_load", ex.CRITERION_LOAD)),
                cond_weight=float(d.get("cond_weight", ex.COND_WEIGHT)))
    if crit["load"] not in ex.LOADS:
        print(f"rrr-exciting-design: {where}: design.criterion_load = {crit['load']!r} is not "
              f"one of {ex.LOADS}", file=sys.stderr)
        return 2
    fig = ex.design_figures(stored, n_grid, lim, **crit)
    print(f"{where}: objective {fig['objective']:.6g}, worst relative deviation "
          f"{fig['rel_std_max']:.6g} ({fig['rel_std_worst']}), cond {fig['cond']:.6g} "
          f"recomputed (file: {a.get('objective')}, {a.get('rel_std_max')}, {a.get('cond')}), "
          f"{len(problems)} limit problems")
    for key in ("objective", "rel_std_max", "cond"):
        v, v_file = fig[key], a.get(key)
        if isinstance(v_file, bool) or not isinstance(v_file, (int, float)) \
                or abs(v - v_file) > COND_RTOL * abs(v):
            bad.append(f"achieved.{key} = {v_file!r} but the coefficients give {v:.9g} "
                       f"(tolerance {COND_RTOL:g} relative)")
    if a.get("rel_std_worst") != fig["rel_std_worst"]:
        bad.append(f"achieved.rel_std_worst = {a.get('rel_std_worst')!r} but the coefficients "
                   f"give {fig['rel_std_worst']!r}")
    if not quick:
        _, meta, problems2 = design(int(d.get("seed", 0)), stored.n_harmonics,
                                    int(d.get("n_starts", 4)), int(d.get("maxiter", 80)),
                                    n_grid, t_move, crit["fraction"], crit["load"],
                                    crit["cond_weight"])
        f, f2 = 10.0 ** fig["objective"], 10.0 ** meta["achieved"]["objective"]
        print(f"re-derived: 10^objective {f2:.6g} (stored {f:.6g}), {len(problems2)} limit "
              "problems")
        if f2 < f * (1.0 - REDERIVE_RTOL):
            bad.append(f"a re-derivation reaches 10^objective {f2:.6g}, better than the stored "
                       f"{f:.6g} by more than {REDERIVE_RTOL:.0%}: re-run --write-packaged")
        if f2 > f * (1.0 + REDERIVE_RTOL):
            print(f"note: the re-derivation ended in a worse local minimum ({f2:.6g}); the "
                  "stored file stays valid")
    for b in bad:
        print(f"DIFFERS: {b}")
    return 3 if bad else 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="rrr-exciting-design", description=__doc__.split("\n")[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--harmonics", type=int, default=6, help="N harmonics of 0.1 Hz")
    ap.add_argument("--starts", type=int, default=4, help="random starts of the optimiser")
    ap.add_argument("--maxiter", type=int, default=80, help="SLSQP iterations per start")
    out = ap.add_mutually_exclusive_group()
    out.add_argument("--out", type=Path, default=None, help="write here (default "
                     "out/exciting.yaml)")
    out.add_argument("--write-packaged", action="store_true",
                     help="write over the packaged config/exciting.yaml")
    ap.add_argument("--check", action="store_true", help="validate the stored file (--file "
                    "or the packaged one) and compare a re-derivation; writes nothing")
    ap.add_argument("--quick", action="store_true", help="with --check: no re-derivation")
    ap.add_argument("--file", type=Path, default=None, help="the file --check reads")
    args = ap.parse_args(argv)
    if args.check:
        return check(args.file, args.quick)
    if args.harmonics < 2 or args.starts < 1 or args.maxiter < 1:
        ap.error("--harmonics must be >= 2, --starts and --maxiter >= 1")
    traj, meta, problems = design(args.seed, args.harmonics, args.starts, args.maxiter)
    a = meta["achieved"]
    print(f"objective {a['objective']:.4g} (started at {a['objective_start']:.4g}): worst "
          f"relative deviation {a['rel_std_max']:.4g} ({a['rel_std_worst']}; started at "
          f"{a['rel_std_max_start']:.4g})")
    print(f"cond {a['cond']:.4g} (column-scaled W; information matrix {a['cond_information']:.4g}, "
          f"unscaled {a['cond_unscaled']:.4g}); started at {a['cond_start']:.4g}")
    print(f"peaks: qd {a['qd_peak']} rad/s, qdd {a['qdd_peak']} rad/s², lowest tip z "
          f"{a['z_min_reached']} m; torques {a['tau_peak']}")
    if problems:
        for p in problems:
            print(f"LIMIT: {p}")
        print("rrr-exciting-design: the optimised trajectory breaks a limit; nothing written",
              file=sys.stderr)
        return 1
    path = ex.default_path() if args.write_packaged else (args.out or Path("out/exciting.yaml"))
    path.parent.mkdir(parents=True, exist_ok=True)
    ex.save_exciting(path, traj, meta)
    print(f"wrote {path}")
    if not args.write_packaged:
        print(f"to use it: copy it to {ex.default_path()} (or run with --write-packaged), "
              "or set trajectory_node's exciting.file to it")
    return 0


if __name__ == "__main__":
    sys.exit(main())
