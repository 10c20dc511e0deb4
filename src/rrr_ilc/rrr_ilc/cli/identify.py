"""rrr-identify: identify the dynamic model by repeated trials over the node graph.

    rrr-identify [--load rod|no_rod|rod_payload | --all-loads] [--trials 6] [--out out/identify/<time>]
                 [--resume] [--gamma 1.0] [--no-validate] [--write-packaged]
                 [bringup options: --mode --seed --set node.param=value --config]

One session per load case (docs/identification.md, "Running a session"):

1. the exciting trajectory (trajectory_node ``type: exciting``) is checked against its
   limits before anything runs (a violation: exit 2 with the reason);
2. the graph starts with that trajectory, the plant and the controller on the load, and
   the controller's ``torque_pd`` law (trial feedback 2);
3. trial k: homing, then the runner publishes the trial's torque feedforward
   tau_ff = R(q_r, qd_r, qdd_r) p_k on /tau_ff (computed here for the whole plan, p_0 = 0)
   and runs the trial into ``<out>/<load>/trial_NNN/bag``; after it, the batch-adaptive
   update p_{k+1} = p_k + K_r <R_r, ed + beta s(e)> from that bag alone
   (``rrr_ilc.identify_data``: what the controller measured and estimated) is saved
   as ``p_NNN.yaml`` and in ``manifest.json`` (``rrr_ilc.session``: a session folder can
   be continued with ``--resume``);
4. a trial that did not finish, or an update that would make p non-finite or exceed its
   bound, stops the session with the reason; the last good estimate stays;
5. cross-check: ordinary and weighted least squares on the same recorded samples, and
   WLS with the weakly excited combinations held at their nominal values (WLS-prior);
6. validation (unless ``--no-validate``): the writing task with PD feedback and the
   nominal model; every candidate's torque prediction against the applied torque there
   (NRMSE per joint) chooses the load's model (the best with a positive-definite mass
   matrix); then trials with it and with the plant's true model, tracking errors side by
   side (three graph runs);
7. the report: ``<out>/<load>/report.md`` and ``report.json`` (estimates per trial, their
   error to the truth, the torque NRMSE, the tracking errors), ``convergence.png``,
   ``validation_torque.png``; ``<out>/summary.md`` over the loads.

Only the evaluation reads the plant's truth (``rrr_sim.truth``): the estimates never
depend on it. ``--write-packaged`` copies each load's model (the validation's choice;
without validation the batch-adaptive estimate) to the packaged
``rrr_control/config/model_identified_<load>.yaml`` (what ``controller_node`` loads with
``model_params: identified``); a load whose model is refused is not packaged (exit 1).

Exit codes: 0 every session (and validation) ran; 1 a trial aborted, an update was refused
or the graph failed; 2 bad options, configuration or trajectory.
"""
from __future__ import annotations

import argparse
import json
import signal
import sys
import time
from pathlib import Path

import numpy as np

from rrr_bringup.bringup import add_graph_arguments
from rrr_bringup.graph import Graph
from rrr_bringup.graph_config import GraphError
from rrr_ilc.identify_config import IdentifyConfig, IdentifyConfigError
from rrr_ilc.identify_data import ls_samples, read_trial
from rrr_ilc.identify_report import (evaluation_truth, relative_error, significant,
                                         trials_to_tolerance, write_report, write_summary_all)
from rrr_bringup.signals import exit_code_of, install_signal_handlers
from rrr_bringup.trial import (EXIT_ABORTED, EXIT_OK, EXIT_REFUSED, TrialError, TrialRunner, TrialSpec,
                               error_exit_code)
from rrr_bringup.trial_plan import PLAN_KEYS, trajectory_params
from rrr_bringup.trial_summary import summarise
from rrr_common.paths import config_path
from rrr_common.protocol import LOAD_CASES

EXIT_CONFIG = 2


class SessionStop(RuntimeError):
    """The session cannot go on (trial not finished, update refused); message says why."""


def _plan_reference(params: dict):
    """(plan, Q, QD, QDD) of the trajectory node's parameters (the exact joint reference
    the graph will publish)."""
    from rrr_trajectory.plan import joint_reference, make_plan
    cfg = {k: v for k, v in params.items() if k.split(".", 1)[0] in PLAN_KEYS
           and not (k == "startup.q_start" and not v)}
    plan = make_plan(cfg)
    Q, QD, QDD = joint_reference(plan)
    return plan, Q, QD, QDD


def _exciting_problems(params: dict) -> list[str]:
    """Limit violations of the exciting trajectory the graph would run ([] = none)."""
    from rrr_trajectory.exciting import check_limits, load_exciting
    path = params.get("exciting.file") or None
    traj = load_exciting(path)
    return check_limits(traj)


def _say(quiet: bool, text: str) -> None:
    if not quiet:
        print(text, flush=True)


SESSION_WAITS = ["homing_node.handover_timeout=20.0", "plant_node.command_timeout=30.0"]
"""Graph overrides of an identification session (lock-step): homing, done, holds the arm up
to 20 s for the next trial while the update from the last bag is computed (the runner
announces the trial at once, rrr_bringup.trial.TrialRunner.announce; the default 2 s is made
for a runner that just waits), and the plant's command_timeout stays above it (the chain of
waits, rrr_common.waits). The runner's fault_timeout (identify.yaml) sits above both."""


def _graph(args, out: Path, load: str, trajectory: str, extra: list[str]) -> Graph:
    overrides = SESSION_WAITS + list(args.overrides) + [f"trajectory_node.type={trajectory}",
                                                        f"plant_node.load={load}",
                                                        f"controller_node.load={load}"] + extra
    return Graph(args.config, mode=args.mode, seed=args.seed, overrides=overrides,
                 namespace=args.namespace, log_dir=out / "logs", echo="warn",
                 compose=args.compose)


def law_and_gains(graph: Graph, load: str, cfg: IdentifyConfig, Q, QD, QDD):
    """The batch-adaptive law of a session on this graph: the controller's torque_pd gains
    (the same rule as controller_node: rrr_control.torque_pd.resolve_gains), its delay,
    beta, a and gamma of identify.yaml, the reference (Q, QD, QDD)."""
    from rrr_control.torque_pd import ID_BANDWIDTH, ID_DAMPING, resolve_gains
    from rrr_ilc.identification import BatchAdaptive
    from rrr_kinematics.dynamics import Dynamics
    from rrr_kinematics.regressor import BaseRegressor
    cp = trajectory_params(graph, node="controller_node")
    dyn = Dynamics(load=load)      # the nominal model: what a user designs the gains from
    kp, kd = resolve_gains(cp.get("id_kp") or [], cp.get("id_kd") or [], dyn,
                           float(cp.get("id_bandwidth", ID_BANDWIDTH)),
                           float(cp.get("id_damping", ID_DAMPING)))
    delay = int(cp.get("delay_samples", 2))
    reg = BaseRegressor(load=load)
    law = BatchAdaptive(reg, beta=cfg.beta, a=cfg.a, gain=cfg.gamma, Kp=kp, Kd=kd,
                        reference=(Q, QD, QDD), Ts=cfg.Ts, dynamics=dyn, delay=delay,
                        gain_rule=cfg.gain_rule)
    return reg, law, kp, kd, delay


def run_session(args, cfg: IdentifyConfig, load: str, out: Path) -> dict:
    """One identification session of ``load`` into ``out`` (its folder); returns the
    report dict. Raises SessionStop / TrialError / GraphError."""
    from rrr_ilc.identification import IdentificationError
    from rrr_ilc.session import Session, SessionError

    quiet = args.quiet
    if (out / "manifest.json").exists() and not args.resume:
        raise TrialError(f"{out} holds a session already: --resume continues it, or choose "
                         "another --out", EXIT_REFUSED)
    graph = _graph(args, out, load, "exciting", [])
    tparams = trajectory_params(graph)
    problems = _exciting_problems(tparams)
    if problems:
        raise TrialError("the exciting trajectory violates its limits: " + "; ".join(problems[:5])
                         + (f" (and {len(problems) - 5} more)" if len(problems) > 5 else ""),
                         EXIT_REFUSED)
    plan, Q, QD, QDD = _plan_reference(tparams)
    try:
        reg, law, kp, kd, delay = law_and_gains(graph, load, cfg, Q, QD, QDD)
    except IdentificationError as ex:
        raise TrialError(f"identification law: {ex}", EXIT_REFUSED) from None
    rep = law.report
    if rep is None or not rep.ok:
        raise TrialError("batch-adaptive gains violate the convergence condition: "
                         + (rep.text if rep else "no report"), EXIT_REFUSED)
    try:
        session = Session(out, config={
            "load": load, **cfg.session_fields(), "id_kp": kp.tolist(), "id_kd": kd.tolist(),
            "delay_samples": delay, "seed": graph.seed, "mode": graph.mode, "n": int(Q.shape[0]),
            "exciting_file": tparams.get("exciting.file") or "packaged",
            "exciting_periods": tparams.get("exciting.periods")})
        p, first = session.resume(reg)
    except SessionError as ex:
        raise TrialError(str(ex), EXIT_REFUSED) from None
    if p is None:
        p = law.initial()
    truth = evaluation_truth(reg, graph, load)   # evaluation only: printed, never used
    sig = significant(reg, truth, Q, QD, QDD, cfg.significance)
    _say(quiet, f"[identify] {load}: {reg.m} base parameters ({int(sig.sum())} significant), "
                f"trial of {Q.shape[0]} samples, id_kp {np.round(kp, 2).tolist()}, id_kd "
                f"{np.round(kd, 3).tolist()}, beta {law.beta:g}, a {law.a:g}; {rep.text}; "
                f"session {out}" + (f" (resumed at trial {first})" if first > 1 else ""))
    stop_reason = ""
    # --trials counts trials with an estimate: a resumed session repeats the failed or
    # interrupted ones under new numbers (a number is never reused: its folder holds its bag)
    last = cfg.trials + sum(t["status"] == "failed" for t in session.trials)
    if first <= last:
        runner = None
        try:
            runner = TrialRunner(graph, start_delay=cfg.start_delay, margin=cfg.margin,
                                 fault_timeout=cfg.fault_timeout, progress=not quiet)
            with runner:
                graph.start(wait=False)
                for k in range(first, last + 1):
                    tau_ff = law.feedforward(p, Q, QD, QDD)
                    folder = session.trial_dir(k)
                    spec = TrialSpec("exciting", "torque_pd", n=int(Q.shape[0]),
                                     name=folder.name, trial_id=k, tau_ff=tau_ff)
                    res = runner.run_trial(spec, out, analyse=False)
                    if res.ok and k < last:
                        runner.announce(k + 1)   # homing holds for it while we compute
                    summarise(res, plots=False)  # (completeness: finished may become incomplete)
                    if not res.ok:
                        session.set_status(k, "failed", f"trial {res.status}: {res.reason}")
                        stop_reason = f"trial {k} {res.status}: {res.reason}"
                        break
                    try:
                        data = read_trial(res.bag)
                        p_next = law.update(p, data, trial=k)
                    except IdentificationError as ex:
                        session.set_status(k, "failed", f"update refused: {ex}")
                        stop_reason = (f"trial {k}: update refused, the estimate after trial "
                                       f"{k - 1} is kept: {ex}")
                        break
                    session.save_estimate(k, p_next, reg, note=f"after trial {k} of {load}")
                    err = relative_error(p_next, truth)
                    _say(quiet, f"[identify] {load} trial {k}/{last}: RMS e "
                                f"{np.round(np.sqrt(np.mean(data.e**2, axis=0)) * 1e3, 3).tolist()} "
                                f"mrad, |dp| {np.linalg.norm(p_next - p):.4g}; evaluation: worst "
                                f"significant parameter {np.max(np.abs(err[sig])) * 100:.2f} % "
                                f"off the truth")
                    p = p_next
        finally:
            graph.stop()
    estimates = session_estimates(session, reg)
    if not estimates:
        raise SessionStop(stop_reason or "no trial finished")
    ls = _least_squares(session, reg, delay, cfg, (Q, QD, QDD))
    report = {"load": load, "names": list(reg.names), "truth": truth.tolist(),
              "significant": sig.tolist(), "trials": [n for n, _ in estimates],
              "estimates": [q.tolist() for _, q in estimates], "stop_reason": stop_reason,
              "condition": rep.text, "least_squares": ls, "id_kp": kp.tolist(),
              "id_kd": kd.tolist(), "beta": law.beta, "a": law.a,
              "L_r_cond": law.L_r_cond,
              "trials_to_tolerance": trials_to_tolerance(estimates, truth, sig, cfg.tolerance),
              "tolerance": cfg.tolerance, "significance": cfg.significance,
              "session": str(out), "validation_trajectory": cfg.validation_trajectory,
              "model_file": str(out / f"p_{estimates[-1][0]:03d}.yaml")}
    from rrr_control.computed_torque import mass_matrix_problem, save_model_params
    # the candidates for the load's model: the batch-adaptive estimate and the three least-
    # squares fits (OLS, WLS, WLS-prior) of the same samples (files next to the p_NNN.yaml)
    cands = {"batch_adaptive": (estimates[-1][1], Path(report["model_file"]))}
    for name in ("wls", "ols", "wls_prior"):
        f = out / f"p_{name}.yaml"
        save_model_params(f, reg, np.asarray(ls[name]["p"]), load=load,
                          note=f"{name.upper()} of the session's trials {report['trials']}")
        cands[name] = (np.asarray(ls[name]["p"]), f)
    problems = {k: mass_matrix_problem(reg, v[0]) for k, v in cands.items()}
    report["model_problems"] = {k: v for k, v in problems.items() if v}
    report["model_problem"] = problems["batch_adaptive"]
    for k, v in report["model_problems"].items():
        _say(quiet, f"[identify] {load}: the {k} estimate is refused as a model: {v}")
    if args.validate:
        report["validation"] = validate(args, cfg, load, out, cands, problems, reg, delay,
                                        truth)
        choice = report["validation"]["choice"]
        report["model_choice"] = choice
        if choice is not None:   # else every candidate was refused: model_problem says why
            report["model_file"] = str(cands[choice][1])
            report["model_problem"] = problems[choice]
    elif report["model_problem"]:
        report["model_choice"] = None
    else:
        report["model_choice"] = "batch_adaptive"
    write_report(out, report, reg)
    return report


def session_estimates(session, reg) -> list[tuple[int, np.ndarray]]:
    """[(trial n, p after it)] of the session's ``ok`` trials, in order."""
    return [(int(t["n"]), np.array([t["p"][k] for k in reg.names], dtype=float))
            for t in session.trials if t["status"] == "ok" and t.get("p") and t["n"] >= 1]


def _least_squares(session, reg, delay: int, cfg, ref) -> dict:
    """OLS and WLS of the session's samples; ``wls_prior``: WLS with the combinations that
    carry less than ``significance`` of a joint's torque on the reference *in the nominal
    model* (what a user knows beforehand; never the truth) held at their nominal values."""
    from rrr_ilc.identification import least_squares, least_squares_fixed
    Qs, QDs, QDDs, TAUs = [], [], [], []
    for _, folder in _ok_trials(session):
        d = read_trial(folder / "bag")
        q, qd, qdd, tau = ls_samples(d, delay)
        step = max(1, cfg.ls_stride)
        Qs.append(q[::step]); QDs.append(qd[::step]); QDDs.append(qdd[::step]); TAUs.append(tau[::step])
    Q, QD, QDD, TAU = (np.vstack(x) for x in (Qs, QDs, QDDs, TAUs))
    out = {"samples": int(Q.shape[0])}
    for name, w in (("ols", False), ("wls", True)):
        p, cov = least_squares(reg, Q, QD, QDD, TAU, weights="wls" if w else None)
        out[name] = {"p": p.tolist(), "std": np.sqrt(np.clip(np.diag(cov), 0, None)).tolist()}
    p_nom = reg.base_params()
    weak = ~significant(reg, p_nom, *ref, cfg.significance)
    out["wls_prior"] = {"p": least_squares_fixed(reg, Q, QD, QDD, TAU, weak, p_nom).tolist(),
                        "fixed": [n for n, w in zip(reg.names, weak) if w]}
    return out


def _ok_trials(session):
    return [(t["n"], session.folder / t["folder"]) for t in session.trials
            if t["status"] == "ok" and t.get("folder")]


def validate(args, cfg, load: str, out: Path, cands: dict, problems: dict, reg, delay: int,
             truth) -> dict:
    """Validation on the writing task with PD (docs/identification.md, "Validation").

    1. A trial with the nominal model: a loop no estimate shaped. Every candidate's torque
       prediction R(q, qd, qdd) p̂ against the torque applied there (NRMSE per joint, as
       [T, §4.5.2] compared its model with the PD's output), and the plant truth's (the
       floor no rigid-body + friction model can beat: ripple, Stribeck).
    2. The load's model: the candidate (batch adaptive, WLS, OLS, WLS-prior) with the least
       mean NRMSE among those the controller accepts (positive-definite D): chosen on data
       that none of them was fitted to, never on the truth.
    3. Trials with it and with the plant's true model; tracking errors side by side."""
    from rrr_ilc.identification import torque_nrmse
    res_all = {}
    vout = out / "validation"
    if vout.exists():   # a resumed session validates again; the earlier validation is kept
        vout.rename(out / time.strftime("validation.%Y%m%d-%H%M%S",
                                        time.localtime(vout.stat().st_mtime)))
    runs = [("nominal", "nominal"), ("identified", None), ("plant_truth", "plant_truth")]
    for label, model in runs:
        if label == "identified":
            ok = {k: v for k, v in res_all["candidates"].items() if not problems[k]}
            choice = min(ok, key=lambda k: float(np.mean(ok[k]))) if ok else None
            res_all["choice"] = choice
            Rn, tau, nq = res_all.pop("_nominal_trial")
            pred = Rn @ cands[choice or "batch_adaptive"][0]
            res_all["torque"] = {"nrmse": torque_nrmse(pred, tau).tolist(), "trial": "nominal",
                                 "model": choice or "batch_adaptive",
                                 "t": (np.arange(nq) * cfg.Ts).tolist()[::10],
                                 "pred": pred[::10].tolist(), "applied": tau[::10].tolist()}
            if not ok:
                res_all[label] = {"bag": None, "joint_error": None, "tip_error": None,
                                  "tip_error_true": None, "skipped": "every candidate refused"}
                continue
            model = str(cands[choice][1])
        graph = _graph(args, vout, load, cfg.validation_trajectory,
                       [f"controller_node.model_params={model}"])
        try:
            runner = TrialRunner(graph, start_delay=cfg.start_delay, margin=cfg.margin,
                                 fault_timeout=cfg.fault_timeout, progress=not args.quiet)
            with runner:
                graph.start(wait=False)
                res = runner.run_trial(TrialSpec(cfg.validation_trajectory, "pd",
                                                 name=f"{label}_{cfg.validation_trajectory}_pd"),
                                       vout, analyse=True)
        finally:
            graph.stop()
        if not res.ok:
            raise SessionStop(f"validation trial with the {label} model {res.status}: {res.reason}")
        s = res.summary
        res_all[label] = {"bag": str(res.bag), "joint_error": s.get("joint_error"),
                          "tip_error": s.get("tip_error"), "tip_error_true": s.get("tip_error_true")}
        if label == "nominal":
            d = read_trial(res.bag)
            q, qd, qdd, tau = ls_samples(d, delay)
            Rn = reg.R_stack(q, qd, qdd)
            res_all["candidates"] = {k: torque_nrmse(Rn @ v[0], tau).tolist()
                                     for k, v in cands.items()}
            res_all["truth_nrmse"] = torque_nrmse(Rn @ np.asarray(truth), tau).tolist()
            res_all["_nominal_trial"] = (Rn, tau, q.shape[0])
    return res_all


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="rrr-identify", description=__doc__.splitlines()[0])
    ap.add_argument("--all-loads", action="store_true",
                    help="one session per load case (no_rod, rod, rod_payload) instead of --load")
    ap.add_argument("--trials", type=int, default=None, help="trials per session")
    ap.add_argument("--gamma", type=float, default=None, help="adaptation gain factor")
    ap.add_argument("--out", default=None, help="output folder (default out/identify/<time>)")
    ap.add_argument("--resume", action="store_true",
                    help="continue the session(s) in --out (same configuration)")
    ap.add_argument("--no-validate", dest="validate", action="store_false",
                    help="skip the writing-task validation")
    ap.add_argument("--write-packaged", action="store_true",
                    help="copy each final estimate to rrr_control's packaged "
                         "model_identified_<load>.yaml")
    ap.add_argument("--identify-config", default=None,
                    help="session/law settings YAML (default rrr_ilc's config/identify.yaml)")
    ap.add_argument("--quiet", action="store_true", help="no progress lines")
    add_graph_arguments(ap)
    args = ap.parse_args(argv)
    if args.model is not None:
        ap.error("--model: a session runs torque_pd trials (no model); the validation runs the "
                 "nominal, identified and true models itself")
    if args.all_loads and args.load:
        ap.error("--all-loads and --load exclude each other")
    try:
        cfg = IdentifyConfig.load(args.identify_config)
        cfg = cfg.with_options(trials=args.trials, gamma=args.gamma)
    except IdentifyConfigError as ex:
        print(f"rrr-identify: {ex}", file=sys.stderr)
        return EXIT_CONFIG
    if args.resume and not args.out:
        ap.error("--resume needs --out (the session folder to continue)")
    out = Path(args.out or Path("out") / "identify" / time.strftime("%Y%m%d-%H%M%S"))
    loads = list(LOAD_CASES) if args.all_loads else [args.load or "rod"]
    install_signal_handlers()
    reports = []
    code = EXIT_OK
    try:
        for load in loads:
            rep = run_session(args, cfg, load, out / load)
            reports.append(rep)
            if rep.get("stop_reason"):
                print(f"rrr-identify: {load}: {rep['stop_reason']}", file=sys.stderr)
                code = EXIT_ABORTED
            if args.write_packaged and (rep.get("model_problem") or not rep.get("model_choice")):
                print(f"rrr-identify: {load}: not packaged: "
                      f"{rep.get('model_problem') or 'no candidate model accepted'}",
                      file=sys.stderr)
                code = EXIT_ABORTED
            elif args.write_packaged:
                dst = config_path("rrr_control", f"model_identified_{load}.yaml", must_exist=False)
                _write_packaged(Path(rep["model_file"]), dst, load, rep)
                _say(args.quiet, f"[identify] {load}: wrote {dst}")
    except (TrialError, GraphError) as ex:
        print(f"rrr-identify: {ex}", file=sys.stderr)
        return error_exit_code(ex)
    except SessionStop as ex:
        print(f"rrr-identify: {ex}", file=sys.stderr)
        return EXIT_ABORTED
    except KeyboardInterrupt as ex:
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        print(f"rrr-identify: interrupted ({ex or 'SIGINT'}); the session folders in {out}/ "
              "hold every finished trial and estimate (continue with --resume)", file=sys.stderr)
        return exit_code_of(ex)
    finally:
        if reports:
            write_summary_all(out, reports)
    print(f"[identify] report: {out}/summary.md")
    return code


def _write_packaged(src: Path, dst: Path, load: str, rep: dict) -> None:
    import yaml
    doc = yaml.safe_load(src.read_text())
    doc["load"] = load
    doc["source"] = "identified"
    doc["note"] = (f"identified by rrr-identify --load {load} (session {rep['session']}, "
                   f"trials {rep['trials'][0]}-{rep['trials'][-1]}, {rep.get('model_choice')} "
                   "estimate, chosen by the validation torque NRMSE); re-derive: rrr-identify "
                   "--all-loads --write-packaged")
    dst.write_text(yaml.safe_dump(doc, sort_keys=False, allow_unicode=True))
    json.dumps(rep.get("trials"))  # (validated serialisable: the report has it)


if __name__ == "__main__":
    sys.exit(main())
