"""rrr-learn: a learning session over the node graph (docs/learning.md).

    rrr-learn [--feedback pd|hinf] [--trials 10] [--trajectory writing] [--load rod]
              [--out out/learn/<time>] [--resume DIR] [--gain 1.0] [--filters PATH]
              [--quiet] [bringup options: --mode --seed --set node.param=value --config]

Per trial k (the coordinator, :class:`Learner`):

1. the runner homes the arm through the schedule protocol, publishes u_k on /u_ilc for
   that trial (latched, keyed by its k0), runs the trial and records every 1 kHz topic to
   ``trial_NNN/bag`` (rrr_bringup.trial);
2. from the bag alone: the u_ilc the controller applied (/controller/state) must equal
   u_k sample by sample, the error e_k = q_r − q (/e) must be complete and finite;
3. offline: u_{k+1} = Q (u_k + gain · L e_k) per joint (rrr_ilc.laws, the filters of
   rrr-ilc-design in rrr_ilc's config/ilc_filters.yaml for the feedback law), checked by the
   divergence guard (a diverging trial or a saturating update: back to the best u, half the
   gain); e_k, u_{k+1} and the manifest are written atomically (rrr_ilc.learn_session);
4. the next trial.

``--resume DIR`` continues a session from its last complete trial (a trial cut short, or
recorded but not learnt from, is marked and never learnt from). Only the analysis reads
the plant's truth (the true tip error in the report): the learning does not.

Output (``--out``): the session folder, and report.md / report.json / PNGs (RMS per trial
of joint and tip errors, error time plots of trials 1, 2 and the last, their spectra, the
learnt u per joint).

Exit codes: 0 every trial ran and was learnt from; 1 the session stopped (a trial did
not finish, non-finite data, the guard's gain fell below its minimum); 2 bad options or
configuration; 130/143 interrupted (the folder keeps every complete trial).
"""
from __future__ import annotations

import argparse
import signal
import sys
import time
from pathlib import Path

import numpy as np

from rrr_bringup.bringup import add_graph_arguments, graph_overrides
from rrr_bringup.graph import Graph
from rrr_bringup.graph_config import GraphError
from rrr_bringup.signals import exit_code_of, install_signal_handlers
from rrr_bringup.trial import EXIT_ABORTED, EXIT_REFUSED, TrialError, TrialRunner, TrialSpec
from rrr_bringup.trial_plan import plan_n, trajectory_params
from rrr_bringup.trial_summary import summarise
from rrr_ilc.laws import (Guard, IlcLaw, LearningError, check_signal, error_rms, growth, guard,
                          lowered_cutoffs)
from rrr_ilc.session import SessionError

EXIT_OK, EXIT_STOPPED, EXIT_CONFIG = 0, 1, 2
TRAJECTORIES = ("writing", "circle")


class SessionStop(RuntimeError):
    """The session cannot go on; the message says why (nothing learnt from the trial)."""


def _say(quiet: bool, text: str) -> None:
    if not quiet:
        print(text, flush=True)


def read_trial(bag, u_sent: np.ndarray):
    """(e (n, 3) [rad], TrialData) of a learning trial's bag; SessionStop naming the sample
    and joint if the error is incomplete or not finite, or the applied u_ilc is not u_sent."""
    from rrr_bringup.analysis import load_bag
    td = load_bag(bag)
    n = u_sent.shape[0]
    for base in ("/e", "/controller/state"):
        missing = td.missing(base)
        if missing:
            raise SessionStop(f"{bag}: {base} lacks {len(missing)} of {td.n} samples (first "
                              f"trial sample {missing[0]}): not learnt from")
    if td.n != n:
        raise SessionStop(f"{bag}: {td.n} samples, the feedforward has {n}")
    applied = td.arrays["ctrl12"][:, 9:12]
    bad = np.argwhere(applied != u_sent)
    if bad.size:
        i, j = bad[0]
        raise SessionStop(f"{bag}: the controller applied u_ilc {applied[i, j]!r} at trial sample "
                          f"{int(i)}, joint {int(j) + 1}; {u_sent[i, j]!r} was sent")
    try:
        e = check_signal(td.e, f"{bag}: /e", n)
    except LearningError as ex:
        raise SessionStop(str(ex)) from None
    return e, td


def d_max_along(params: dict, load: str) -> tuple[np.ndarray, np.ndarray]:
    """(max_k D_jj(q_r[k]) per joint over the trial's reference, the motor limits tau_max):
    the guard's torque bound."""
    from rrr_bringup.identify import _plan_reference
    from rrr_kinematics.dynamics import Dynamics
    _, Q, _, _ = _plan_reference(params)
    dyn = Dynamics(load=load)
    idx = np.linspace(0, len(Q) - 1, min(len(Q), 400)).astype(int)
    return np.max([np.diag(dyn.D(Q[i])) for i in idx], axis=0), np.asarray(dyn.tau_max, float)


class Learner:
    """The coordinator of one session: trials over ``runner``, updates from the bags."""

    def __init__(self, session, law: IlcLaw, runner: TrialRunner, spec: dict, d_max, tau_max,
                 g: Guard, quiet: bool = False):
        self.s, self.law, self.runner, self.spec = session, law, runner, spec
        self.d_max, self.tau_max, self.g, self.quiet = d_max, tau_max, g, quiet

    def run(self, trials: int) -> str:
        """Run up to trial ``trials``; returns '' or why the session stopped."""
        st = self.s.state()
        gain = st["gain"] if st["gain"] is not None else self.law.gain
        if st["ok"] and st["ok"][-1].get("q_cutoffs_next"):
            self.law = self.law.with_cutoffs({int(j): v for j, v in
                                              st["ok"][-1]["q_cutoffs_next"].items()})
        rms_hist = [t["rms_total"] for t in st["ok"]]
        k, u_from = st["next"], st["u_from"]
        done = len(st["ok"])
        while done < trials:
            u = self.s.load_u(u_from)
            self.s.begin(k, u_from)
            t0 = time.monotonic()
            res = self.runner.run_trial(TrialSpec(self.spec["trajectory"], self.spec["feedback"],
                                                  n=u.shape[0], name=f"trial_{k:03d}",
                                                  trial_id=k, u_ilc=u),
                                        self.s.folder, analyse=False)
            if res.ok and done + 1 < trials:
                self.runner.announce(k + 1)
            summ = summarise(res, plots=False)
            if not res.ok:
                self.s.fail(k, f"trial {res.status}: {res.reason}")
                return f"trial {k} {res.status}: {res.reason}"
            try:
                e, _ = read_trial(res.bag, u)
            except SessionStop as ex:
                self.s.fail(k, str(ex))
                return str(ex)
            t1 = time.monotonic()
            u_next = self.law.update(u, e, gain)
            notes = []
            ok_trials = [t for t in self.s.trials if t["status"] == "ok"]
            if ok_trials:     # the growth rule: against the first and the previous trial
                e_first = np.load(self.s.e_path(ok_trials[0]["k"]))
                e_prev = np.load(self.s.e_path(ok_trials[-1]["k"]))
                grown = growth(e_first, e_prev, e, self.g.growth)
                new = lowered_cutoffs(self.law.cutoffs(), grown, self.g.min_cutoff_hz)
                if new:
                    j, band, now, prev, first = grown[0]
                    notes.append(f"e{j} grew in {band[0]:g}-{band[1]:g} Hz ({now:.2e} rad against "
                                 f"{prev:.2e} before and {first:.2e} in the first trial): Q "
                                 "cut-off " + ", ".join(f"joint {jj} {self.law.cutoffs()[jj]:g} -> "
                                                        f"{fc:g} Hz" for jj, fc in sorted(new.items())))
                    self.law = self.law.with_cutoffs(new)
                    u_next = self.law.update(u, e, gain)
                    _say(self.quiet, f"[learn] growth rule: {notes[-1]}")
            t_update = time.monotonic() - t1
            rms_j, rms_t = error_rms(e)
            rms_hist.append(rms_t)
            dec = guard(rms_hist, gain, u_next, self.d_max, self.tau_max, self.g)
            figures = {"rms_e": rms_j.tolist(), "rms_total": rms_t,
                       "tip_rms": (summ.get("tip_error") or {}).get("rms"),
                       "tip_rms_true": (summ.get("tip_error_true") or {}).get("rms"),
                       "gain": gain, "action": dec["action"],
                       "reason": "; ".join(notes + ([dec["reason"]] if dec["reason"] else [])),
                       "q_cutoffs_next": {str(j): v for j, v in self.law.cutoffs().items()},
                       "update_s": t_update, "wall_s": time.monotonic() - t0}
            if dec["action"] == "learn":
                self.s.complete(k, e, u_next, k + 1, gain, figures)
                u_from = k + 1
            else:
                best_trial = (ok_trials + [self.s._entry(k)])[dec["best"]]
                self.s.complete(k, e, None, best_trial["u_from"], dec["gain"], figures)
                u_from, gain = best_trial["u_from"], dec["gain"]
                _say(self.quiet, f"[learn] guard: {dec['reason']}")
                if dec["action"] == "stop":
                    return f"divergence guard: {dec['reason']}"
            done += 1
            _say(self.quiet, f"[learn] trial {done}/{trials} (#{k}): RMS e "
                             f"{' / '.join(f'{v * 1e3:.3f}' for v in rms_j)} mrad, tip "
                             + (" / ".join(f"{v * 1e3:.3f}" for v in figures["tip_rms"])
                                if figures["tip_rms"] else "-")
                             + f" mm; update {t_update:.2f} s")
            k += 1
        return ""


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="rrr-learn", description=__doc__.splitlines()[0])
    ap.add_argument("--feedback", choices=("pd", "hinf"), default="pd")
    ap.add_argument("--trials", type=int, default=10, help="complete trials in the session")
    ap.add_argument("--trajectory", choices=TRAJECTORIES, default="writing")
    ap.add_argument("--out", default=None, help="session folder (default out/learn/<time>)")
    ap.add_argument("--resume", default=None, metavar="DIR", help="continue the session in DIR")
    ap.add_argument("--gain", type=float, default=1.0, help="learning gain (0, 1]")
    ap.add_argument("--filters", default=None, help="ilc_filters.yaml (default: rrr_ilc's)")
    ap.add_argument("--guard-factor", type=float, default=1.5,
                    help="a trial whose error RMS exceeds this times the best reverts")
    ap.add_argument("--quiet", action="store_true")
    add_graph_arguments(ap)
    args = ap.parse_args(argv)
    if args.trials < 1:
        ap.error(f"--trials {args.trials}: at least 1")
    if not 0 < args.gain <= 1:
        ap.error(f"--gain {args.gain}: must be in (0, 1]")
    if not args.guard_factor > 1:
        ap.error(f"--guard-factor {args.guard_factor}: must be > 1")
    if args.resume and args.out and Path(args.out) != Path(args.resume):
        ap.error("--resume DIR names the folder; do not give --out as well")
    from rrr_bringup.identify import SESSION_WAITS
    from rrr_ilc.filters import load_filters
    from rrr_ilc.learn_session import LearnSession
    load = args.load or "rod"
    args.load = load
    out = Path(args.resume or args.out or Path("out") / "learn" / time.strftime("%Y%m%d-%H%M%S"))
    if args.resume and not (out / "manifest.json").exists():
        print(f"rrr-learn: --resume {out}: no session there", file=sys.stderr)
        return EXIT_CONFIG
    if not args.resume and (out / "manifest.json").exists():
        print(f"rrr-learn: {out} holds a session already: --resume {out} continues it",
              file=sys.stderr)
        return EXIT_CONFIG
    try:
        filters = load_filters(args.feedback, args.filters)
    except ValueError as ex:
        print(f"rrr-learn: {ex}", file=sys.stderr)
        return EXIT_CONFIG
    overrides = SESSION_WAITS + [f"trajectory_node.type={args.trajectory}"] + graph_overrides(args)
    try:
        graph = Graph(args.config, mode=args.mode, seed=args.seed, overrides=overrides,
                      namespace=args.namespace, log_dir=out / "logs", echo="warn",
                      compose=args.compose)
    except GraphError as ex:
        print(f"rrr-learn: {ex}", file=sys.stderr)
        return EXIT_CONFIG
    params = trajectory_params(graph)
    n = plan_n(params)
    if n <= 0:
        print(f"rrr-learn: the {args.trajectory} trajectory of this configuration cannot be "
              "built", file=sys.stderr)
        return EXIT_CONFIG
    config = {"feedback": args.feedback, "trajectory": args.trajectory, "load": load,
              "seed": args.seed, "gain": args.gain, "overrides": overrides,
              "filters": {str(j): {"L": L.to_dict(), "Q": Q.to_dict()}
                          for j, (L, Q) in sorted(filters.items())}}
    try:
        session = LearnSession(out, config, n)
    except SessionError as ex:
        print(f"rrr-learn: {ex}", file=sys.stderr)
        return EXIT_CONFIG
    d_max, tau_max = d_max_along(params, load)
    law = IlcLaw(filters, args.gain)
    install_signal_handlers()
    stop = ""
    t0 = time.monotonic()
    try:
        with graph, TrialRunner(graph, progress=False, plots=False, fault_timeout=40.0) as runner:
            graph.start(wait=False)
            learner = Learner(session, law, runner,
                              {"trajectory": args.trajectory, "feedback": args.feedback},
                              d_max, tau_max, Guard(factor=args.guard_factor), args.quiet)
            stop = learner.run(args.trials)
    except (TrialError, GraphError) as ex:
        print(f"rrr-learn: {ex}", file=sys.stderr)
        rc = getattr(ex, "code", None) or getattr(ex, "returncode", None)
        return EXIT_REFUSED if rc == 2 else EXIT_ABORTED
    except KeyboardInterrupt as ex:
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        print(f"rrr-learn: interrupted ({ex or 'SIGINT'}); {out} keeps every complete trial "
              f"(continue with --resume {out})", file=sys.stderr)
        return exit_code_of(ex)
    from rrr_bringup.learn_report import write_report
    rep = write_report(out)
    rep["wall_s"] = time.monotonic() - t0
    _say(args.quiet, f"[learn] report: {out}/report.md")
    if stop:
        print(f"rrr-learn: stopped: {stop}", file=sys.stderr)
        return EXIT_STOPPED
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
