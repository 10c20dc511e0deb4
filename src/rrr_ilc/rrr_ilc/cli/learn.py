"""rrr-learn: a learning session over the node graph (docs/learning.md).

    rrr-learn [--feedback pd|hinf] [--trials 10] [--trajectory writing] [--load rod]
              [--out out/learn/<time>] [--resume DIR] [--gain 1.0] [--filters PATH]
              [--learn-from joint|tip] [--repeat K] [--quiet]
              [bringup options: --mode --seed --set node.param=value --config]

The same coordinator runs as a ROS node on a graph that is already up: ``ros2 run rrr_ilc
ilc_node --ros-args --params-file ilc_node.yaml`` (rrr_ilc.ilc_node).

Per trial k (the coordinator, :class:`Learner`):

1. the runner homes the arm through the schedule protocol, publishes u_k on /u_ilc for
   that trial (latched, keyed by its k0), runs the trial and records every 1 kHz topic to
   ``trial_NNN/bag`` (rrr_bringup.trial);
2. from the bag alone: the u_ilc the controller applied (/controller/state) must equal
   u_k sample by sample, the error e_k must be complete and finite: e = q_r − q (/e), or
   with ``--learn-from tip`` the tip sensor's error through J(q_r)⁻¹ (:data:`LEARN_FROM`);
3. offline: u_{k+1} = Q (u_k + gain · L e_k) per joint (rrr_ilc.laws, the filters of
   rrr-ilc-design in rrr_ilc's config/ilc_filters.yaml for the feedback law), checked by the
   divergence guard (a diverging trial or a saturating update: back to the best u, half the
   gain); e_k, u_{k+1} and the manifest are written atomically (rrr_ilc.learn_session);
4. the next trial.

``--repeat K`` then runs K trials with the last u and no learning (status ``repeat``):
the report splits their errors into the reproducible part (their mean) and the
non-reproducible floor, and compares the last learnt trial with that floor.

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
import os
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rrr_bringup.bringup import add_graph_arguments, graph_overrides
from rrr_bringup.graph import Graph
from rrr_bringup.graph_config import GraphError
from rrr_bringup.signals import exit_code_of, install_signal_handlers
from rrr_bringup.trial import TrialError, TrialRunner, TrialSpec, error_exit_code
from rrr_bringup.trial_plan import plan_n, trajectory_params
from rrr_bringup.trial_summary import summarise
from rrr_ilc.laws import (Guard, IlcLaw, LearningError, check_signal, error_rms, growth, guard,
                          lowered_cutoffs, settled_gain)
from rrr_ilc.learning_signal import LEARN_FROM, tip_learning_error
from rrr_ilc.session import SessionError

EXIT_OK, EXIT_STOPPED, EXIT_CONFIG = 0, 1, 2
TRAJECTORIES = ("writing", "circle")


class SessionStop(RuntimeError):
    """The session cannot go on; the message says why (nothing learnt from the trial)."""


def _say(quiet: bool, text: str) -> None:
    if not quiet:
        print(text, flush=True)


def read_trial(bag, u_sent: np.ndarray, learn_from: str = "joint"):
    """(e (n, 3) [rad]: the error the law learns from (:data:`LEARN_FROM`), TrialData) of a
    learning trial's bag; SessionStop naming the sample and joint if a stream it needs is
    incomplete or not finite, or the applied u_ilc is not u_sent."""
    from rrr_bringup.analysis import load_bag
    td = load_bag(bag)
    n = u_sent.shape[0]
    need = ["/e", "/controller/state"] + (["/q_r", "/sim/tip_true"]
                                          if learn_from == "tip" else [])
    for base in need:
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
        if learn_from == "tip":
            tip = check_signal(td.tip_true, f"{bag}: /sim/tip_true", n)
            e = check_signal(tip_learning_error(td.q_r, e, tip),
                             f"{bag}: tip learning error", n)
    except LearningError as ex:
        raise SessionStop(str(ex)) from None
    return e, td


def d_max_along(params: dict, load: str) -> tuple[np.ndarray, np.ndarray]:
    """(max_k D_jj(q_r[k]) per joint over the trial's reference, the motor limits tau_max):
    the guard's torque bound."""
    from rrr_ilc.cli.identify import _plan_reference
    from rrr_kinematics.dynamics import Dynamics
    _, Q, _, _ = _plan_reference(params)
    dyn = Dynamics(load=load)
    idx = np.linspace(0, len(Q) - 1, min(len(Q), 400)).astype(int)
    return np.max([np.diag(dyn.D(Q[i])) for i in idx], axis=0), np.asarray(dyn.tau_max, float)


KILL_AT_ENV = "RRR_ILC_KILL_AT"
"""Fault injection for the resume tests (tests/integration/test_ilc_node.py): ``started:K``
(trial K's first recorded sample) or ``recorded:K`` (trial K's bag complete, before its
update): the coordinator's process SIGKILLs itself there, like a crash or a kill -9."""


class Learner:
    """The coordinator of one session: trials over ``runner``, updates from the bags."""

    def __init__(self, session, law: IlcLaw, runner: TrialRunner, spec: dict, d_max, tau_max,
                 g: Guard, quiet: bool = False, say=None):
        self.s, self.law, self.runner, self.spec = session, law, runner, spec
        self.d_max, self.tau_max, self.g, self.quiet = d_max, tau_max, g, quiet
        self.learn_from = spec.get("learn_from", "joint")
        self.say = say or (lambda text: _say(quiet, text))
        self.k_running: int | None = None
        self.n_total = 0
        self.kill_at = None
        raw = os.environ.get(KILL_AT_ENV, "")
        if raw:
            event, _, k = raw.partition(":")
            self.kill_at = (event, int(k))
            if event == "started":
                runner.hooks.append(lambda ev, _k: self._maybe_kill("started")
                                    if ev == "start" else None)

    def _maybe_kill(self, event: str) -> None:
        if self.kill_at == (event, self.k_running):
            os.kill(os.getpid(), signal.SIGKILL)

    def _trial(self, k: int, u: np.ndarray, more: bool):
        """Run trial k with feedforward u; (TrialResult, summary). ``more``: another trial
        follows (announced at once, so homing holds the arm while the update runs)."""
        self.k_running = k
        res = self.runner.run_trial(TrialSpec(self.spec["trajectory"], self.spec["feedback"],
                                              n=u.shape[0], name=f"trial_{k:03d}",
                                              trial_id=k, u_ilc=u),
                                    self.s.folder, analyse=False)
        if res.ok and more:
            self.runner.announce(k + 1)
        return res, summarise(res, plots=False)

    def _restore(self) -> None:
        """Gain, Q cut-offs, RMS history and the next u from the complete trials."""
        ok = [t for t in self.s.trials if t["status"] == "ok"]
        self.gain = ok[-1]["gain_next"] if ok else self.law.gain
        if ok and ok[-1].get("q_cutoffs_next"):
            self.law = self.law.with_cutoffs({int(j): v for j, v in
                                              ok[-1]["q_cutoffs_next"].items()})
        self.rms_hist = [t["rms_total"] for t in ok]
        self.u_from = ok[-1]["u_next"] if ok else 1

    def _recover(self) -> None:
        """A trial recorded completely but killed before its update (status pending, the
        runner's meta.json says finished): learnt from its bag now, exactly as it would have
        been (the same files, the same u). Any other pending trial is left to the session
        (marked failed: cut short, never learnt from)."""
        from rrr_bringup.analysis import analyse_folder, read_meta
        pend = [t for t in self.s.trials if t["status"] == "pending"]
        if not pend:
            return
        t = pend[-1]
        folder = self.s.folder / f"trial_{t['k']:03d}"
        try:
            meta = read_meta(folder)
        except ValueError:
            return
        if meta.get("status") != "finished" or t["u_from"] != self.u_from:
            return
        try:
            summ = analyse_folder(folder, folder / "bag", plots=False)
        except (ValueError, OSError):
            return
        u = self.s.load_u(t["u_from"])
        self.say(f"[learn] trial #{t['k']} was recorded completely before the interruption: "
                 "learnt from its bag now")
        self._learn(t["k"], u, folder / "bag", summ, time.monotonic(), resumed=True)

    def _learn(self, k: int, u: np.ndarray, bag, summ: dict, t0: float,
               resumed: bool = False) -> str:
        """The update after trial k (recorded with u): e from the bag, u_{k+1}, the guard,
        the files; '' or why the session stops."""
        try:
            e, td = read_trial(bag, u, self.learn_from)
        except SessionStop as ex:
            self.s.fail(k, str(ex))
            return str(ex)
        t1 = time.monotonic()
        gain = self.gain
        u_next = self.law.update(u, e, gain)
        notes = ["learnt on resume (recorded before the interruption)"] if resumed else []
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
                self.say(f"[learn] growth rule: {notes[-1]}")
        t_update = time.monotonic() - t1
        rms_l, rms_t = error_rms(e)           # the learning signal (joint or tip)
        rms_j, _ = error_rms(td.e)            # the encoders' joint error, always
        self.rms_hist.append(rms_t)
        dec = guard(self.rms_hist, gain, u_next, self.d_max, self.tau_max, self.g)
        figures = {"rms_e": rms_j.tolist(), "rms_learn": rms_l.tolist(), "rms_total": rms_t,
                   "tip_rms": (summ.get("tip_error") or {}).get("rms"),
                   "tip_rms_true": (summ.get("tip_error_true") or {}).get("rms"),
                   "gain": gain, "action": dec["action"],
                   "reason": "; ".join(notes + ([dec["reason"]] if dec["reason"] else [])),
                   "q_cutoffs_next": {str(j): v for j, v in self.law.cutoffs().items()},
                   "update_s": t_update, "wall_s": time.monotonic() - t0}
        if dec["action"] == "learn":
            gain_next, why = settled_gain(self.rms_hist, gain, self.g)
            if why:
                figures["reason"] = "; ".join(r for r in (figures["reason"], why) if r)
                self.say(f"[learn] {why}")
            self.s.complete(k, e, u_next, k + 1, gain_next, figures)
            self.u_from, self.gain = k + 1, gain_next
        else:
            best_trial = (ok_trials + [self.s._entry(k)])[dec["best"]]
            self.s.complete(k, e, None, best_trial["u_from"], dec["gain"], figures)
            self.u_from, self.gain = best_trial["u_from"], dec["gain"]
            self.say(f"[learn] guard: {dec['reason']}")
            if dec["action"] == "stop":
                return f"divergence guard: {dec['reason']}"
        n_ok = len([t for t in self.s.trials if t["status"] == "ok"])
        self.say(f"[learn] {self.spec['feedback']} trial {n_ok}/{self.n_total} (#{k}): RMS e "
                 f"{' / '.join(f'{v * 1e3:.3f}' for v in rms_j)} mrad, tip "
                 + (" / ".join(f"{v * 1e3:.3f}" for v in figures["tip_rms"])
                    if figures["tip_rms"] else "-")
                 + f" mm; update {t_update:.2f} s")
        return ""

    def run(self, trials: int, then_more: bool = False) -> str:
        """Run up to trial ``trials``; returns '' or why the session stopped. ``then_more``:
        the caller runs another trial after the last one (it is announced)."""
        self.n_total = trials
        self._restore()
        self._recover()
        st = self.s.state()           # marks what is still pending failed
        k = st["next"]
        done = len(st["ok"])
        while done < trials:
            u = self.s.load_u(self.u_from)
            self.s.begin(k, self.u_from)
            t0 = time.monotonic()
            res, summ = self._trial(k, u, done + 1 < trials or then_more)
            if not res.ok:
                self.s.fail(k, f"trial {res.status}: {res.reason}")
                return f"trial {k} {res.status}: {res.reason}"
            self._maybe_kill("recorded")
            stop = self._learn(k, u, res.bag, summ, t0)
            if stop:
                return stop
            done += 1
            k += 1
        return ""

    def session(self, trials: int, repeat: int = 0, then_more: bool = False) -> str:
        """:meth:`run` up to ``trials``, then :meth:`repeat` ``repeat`` times; '' or why the
        session stopped. ``then_more``: the caller runs another trial after these."""
        stop = self.run(trials, then_more=repeat > 0 or then_more)
        if not stop and repeat:
            stop = self.repeat(repeat, then_more=then_more)
        return stop

    def repeat(self, count: int, then_more: bool = False) -> str:
        """``count`` trials with the session's current u and no update (the repeated trials
        of the reproducible / non-reproducible decomposition, rrr_ilc.learning_analysis):
        listed with status ``repeat`` (never learnt from), their e files kept."""
        st = self.s.state()
        k, u_from = st["next"], st["u_from"]
        u = self.s.load_u(u_from)
        have = len([t for t in self.s.trials if t["status"] == "repeat" and
                    t["u_from"] == u_from])
        for i in range(have, count):
            self.s.begin(k, u_from)
            res, summ = self._trial(k, u, i + 1 < count or then_more)
            if not res.ok:
                self.s.fail(k, f"trial {res.status}: {res.reason}")
                return f"repeated trial {k} {res.status}: {res.reason}"
            try:
                e, td = read_trial(res.bag, u, "joint")
            except SessionStop as ex:
                self.s.fail(k, str(ex))
                return str(ex)
            rms_j, _ = error_rms(td.e)
            self.s.repeated(k, td.e, {"rms_e": rms_j.tolist(),
                                      "tip_rms": (summ.get("tip_error") or {}).get("rms"),
                                      "tip_rms_true": (summ.get("tip_error_true") or {}).get("rms")})
            self.say(f"[learn] {self.spec['feedback']} repeated trial {i + 1}/{count} (#{k}, "
                     f"u_{u_from:03d}, no learning): RMS e "
                     f"{' / '.join(f'{v * 1e3:.3f}' for v in rms_j)} mrad")
            k += 1
        return ""


class ConfigProblem(ValueError):
    """A bad option or configuration of a session (exit 2); the message names it."""


@dataclass
class SessionOptions:
    feedback: str = "pd"
    trajectory: str = "writing"
    load: str = "rod"
    seed: int | None = None
    gain: float = 1.0
    guard_factor: float = 1.5
    settle: float = 0.8
    learn_from: str = "joint"
    filters: str | None = None    # ilc_filters.yaml (None: rrr_ilc's)

    def check(self) -> None:
        """ConfigProblem naming the option if a value is out of its range."""
        if self.feedback not in ("pd", "hinf"):
            raise ConfigProblem(f"feedback {self.feedback!r}: one of pd, hinf")
        if self.trajectory not in TRAJECTORIES:
            raise ConfigProblem(f"trajectory {self.trajectory!r}: one of {', '.join(TRAJECTORIES)}")
        if self.learn_from not in LEARN_FROM:
            raise ConfigProblem(f"learn_from {self.learn_from!r}: one of {', '.join(LEARN_FROM)}")
        if not 0 < self.gain <= 1:
            raise ConfigProblem(f"gain {self.gain}: must be in (0, 1]")
        if not self.guard_factor > 1:
            raise ConfigProblem(f"guard_factor {self.guard_factor}: must be > 1")
        if not 0 <= self.settle < 1:
            raise ConfigProblem(f"settle {self.settle}: must be in [0, 1) (0: off)")


def open_session(folder, opts: SessionOptions, params: dict, resume: bool, overrides=()):
    """(LearnSession, IlcLaw, Guard, d_max, tau_max) of a new (``resume`` False) or an
    existing session folder; ConfigProblem (nothing written) if the folder does not fit."""
    from rrr_ilc.filters import load_filters
    from rrr_ilc.learn_session import LearnSession
    opts.check()
    folder = Path(folder)
    if resume and not (folder / "manifest.json").exists():
        raise ConfigProblem(f"resume {folder}: no session there")
    if not resume and (folder / "manifest.json").exists():
        raise ConfigProblem(f"{folder} holds a session already: resume it (--resume {folder}) "
                            "or name a new folder")
    n = plan_n(params)
    if n <= 0:
        raise ConfigProblem(f"the {opts.trajectory} trajectory of this configuration cannot "
                            "be built")
    try:
        filters = load_filters(opts.feedback, opts.filters)
    except ValueError as ex:
        raise ConfigProblem(str(ex)) from None
    config = {"feedback": opts.feedback, "trajectory": opts.trajectory, "load": opts.load,
              "seed": opts.seed, "gain": opts.gain, "settle": opts.settle,
              "learn_from": opts.learn_from,
              "overrides": list(overrides),
              "filters": {str(j): {"L": L.to_dict(), "Q": Q.to_dict()}
                          for j, (L, Q) in sorted(filters.items())}}
    try:
        session = LearnSession(folder, config, n)
    except SessionError as ex:
        raise ConfigProblem(str(ex)) from None
    d_max, tau_max = d_max_along(params, opts.load)
    return (session, IlcLaw(filters, opts.gain), Guard(factor=opts.guard_factor, settle=opts.settle),
            d_max,
            tau_max)


def graph_for(args, log_dir: Path, trajectory: str) -> tuple[Graph, list[str]]:
    """(the graph of a learning session, its overrides: the session waits, the trajectory,
    the user's --load / --model / --set)."""
    from rrr_ilc.cli.identify import SESSION_WAITS
    overrides = SESSION_WAITS + [f"trajectory_node.type={trajectory}"] + graph_overrides(args)
    return Graph(args.config, mode=args.mode, seed=args.seed, overrides=overrides,
                 namespace=args.namespace, log_dir=log_dir, echo="warn",
                 compose=args.compose), overrides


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
    ap.add_argument("--settle", type=float, default=0.8,
                    help="a trial whose error RMS is above this times the previous one's "
                         "halves the gain, down to 0.25 (0: off; docs/learning.md §3)")
    ap.add_argument("--learn-from", choices=LEARN_FROM, default="joint",
                    help="joint: the encoders' error /e (default); tip: the tip sensor's "
                         "error through J(q_r)^-1")
    ap.add_argument("--repeat", type=int, default=0, metavar="K",
                    help="after the learning trials, K trials with the last u and no learning "
                         "(the reproducible / non-reproducible decomposition of the report)")
    ap.add_argument("--quiet", action="store_true")
    add_graph_arguments(ap)
    args = ap.parse_args(argv)
    if args.trials < 0:
        ap.error(f"--trials {args.trials}: at least 0")
    if args.repeat < 0 or args.repeat == 1:
        ap.error(f"--repeat {args.repeat}: 0 or at least 2 (the decomposition needs K >= 2)")
    if args.resume and args.out and Path(args.out) != Path(args.resume):
        ap.error("--resume DIR names the folder; do not give --out as well")
    load = args.load or "rod"
    args.load = load
    out = Path(args.resume or args.out or Path("out") / "learn" / time.strftime("%Y%m%d-%H%M%S"))
    opts = SessionOptions(feedback=args.feedback, trajectory=args.trajectory, load=load,
                          seed=args.seed, gain=args.gain, guard_factor=args.guard_factor,
                          settle=args.settle, learn_from=args.learn_from, filters=args.filters)
    try:
        graph, overrides = graph_for(args, out / "logs", args.trajectory)
        session, law, g, d_max, tau_max = open_session(
            out, opts, trajectory_params(graph), bool(args.resume), overrides)
    except (GraphError, ConfigProblem) as ex:
        print(f"rrr-learn: {ex}", file=sys.stderr)
        return EXIT_CONFIG
    install_signal_handlers()
    stop = ""
    t0 = time.monotonic()
    try:
        with graph, TrialRunner(graph, progress=False, plots=False, fault_timeout=40.0) as runner:
            graph.start(wait=False)
            learner = Learner(session, law, runner, vars(opts), d_max, tau_max, g, args.quiet)
            stop = learner.session(args.trials, args.repeat)
    except (TrialError, GraphError) as ex:
        print(f"rrr-learn: {ex}", file=sys.stderr)
        return error_exit_code(ex)
    except KeyboardInterrupt as ex:
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        print(f"rrr-learn: interrupted ({ex or 'SIGINT'}); {out} keeps every complete trial "
              f"(continue with --resume {out})", file=sys.stderr)
        return exit_code_of(ex)
    from rrr_ilc.learn_report import write_report
    write_report(out)
    _say(args.quiet, f"[learn] report: {out}/report.md ({time.monotonic() - t0:.0f} s)")
    if stop:
        print(f"rrr-learn: stopped: {stop}", file=sys.stderr)
        return EXIT_STOPPED
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
