"""ilc_node: the ILC coordinator as a ROS node on a running graph (docs/learning.md).

    ros2 run rrr_ilc ilc_node --ros-args --params-file ilc_node.yaml [-p trials:=10 ...]
    (without a ROS install: .venv/bin/ilc_node --ros-args ...)

The graph (plant, controller, trajectory, IK, homing nodes) is already up, e.g. from
``rrr-bringup --set homing_node.handover_timeout=20.0 --set plant_node.command_timeout=30.0``
(the session waits: homing holds the arm while the update is computed). Per trial k the
node homes the arm through the schedule protocol, publishes u_k on /u_ilc for that trial
(latched, keyed by its k0), runs the trial and records every 1 kHz topic to
``<session_dir>/trial_NNN/bag`` (rrr_bringup.trial.TrialRunner, whose rclpy node this
node is), computes u_{k+1} = Q (u_k + gain · L e_k) offline from the bag, writes the
session files atomically and goes on (rrr_ilc.cli.learn.Learner: the same coordinator as
``rrr-learn``, which also starts the graph). At the end: the session report
(report.md / report.json / PNGs, rrr_ilc.learn_report) and exit.

Parameters (config/ilc_node.yaml; every one declared with its rule, a bad value stops the
node with one line naming it, exit 2): see :data:`PARAMS`. ``load`` '' takes
plant_node's; the trajectory_node's ``type`` is set to ``trajectory`` between trials if it
differs (trajectory_node validates the new plan).

Exit codes: 0 every trial ran and was learnt from; 1 the session stopped (its reason on
stderr; the folder keeps every complete trial: ``-p resume:=true`` continues it); 2 a bad
parameter or a session folder that does not fit; 130 / 143 SIGINT / SIGTERM (the bag of
a running trial is closed and readable, the trial marked, never learnt from).
"""
from __future__ import annotations

import signal
import sys
import time
from pathlib import Path

from rrr_common.protocol import LOAD_CASES

NAME = "ilc_node"
EXIT_OK, EXIT_STOPPED, EXIT_CONFIG = 0, 1, 2


def _params():
    from rrr_common.params import Param, at_least, greater_than, in_range, one_of
    from rrr_ilc.cli.learn import TRAJECTORIES
    from rrr_ilc.learning_signal import LEARN_FROM
    return [
        Param("session_dir", "out/learn/ilc_node", "session folder: bags, u_k, e_k, manifest"),
        Param("resume", False, "true: continue the session in session_dir from its last "
              "complete trial; false: start a new one (refused if the folder holds one)"),
        Param("trials", 10, "complete (learnt-from) trials of the session, resumed ones "
              "included", at_least(1)),
        Param("repeat", 0, "then this many trials with the last u and no learning (the "
              "reproducible / non-reproducible decomposition; 0 or >= 2)",
              ("must be 0 or >= 2", lambda v: v == 0 or v >= 2)),
        Param("feedback", "pd", "feedback law of the trials (the learning filters follow)",
              one_of("pd", "hinf")),
        Param("trajectory", "writing", "trajectory learnt", one_of(*TRAJECTORIES)),
        Param("learn_from", "joint", "joint: the encoders' error /e; tip: the tip sensor "
              "/sim/tip_true through J(q_r)^-1", one_of(*LEARN_FROM)),
        Param("gain", 1.0, "learning gain", in_range(1e-3, 1.0)),
        Param("guard_factor", 1.5, "a trial whose error RMS exceeds this times the best "
              "reverts to the best u and halves the gain", greater_than(1.0)),
        Param("settle", 0.8, "a trial whose error RMS is above this times the previous "
              "one's halves the gain, down to 0.25 (0: off)",
              ("must be in [0, 1)", lambda v: 0 <= v < 1)),
        Param("filters", "", "ilc_filters.yaml ('': rrr_ilc's packaged filters)"),
        Param("load", "", "load case of the arm ('': plant_node's parameter)",
              one_of("", *LOAD_CASES)),
        Param("start_delay", 500, "k0 = homing done + start_delay [samples]", at_least(300)),
        Param("fault_timeout", 40.0, "[s] wall: no /e progress this long aborts a trial",
              greater_than(0.0)),
        Param("homing_timeout", 180.0, "[s] wall: wait this long for homing done",
              greater_than(0.0)),
    ]


def _namespace(args: list[str]) -> str:
    """The node namespace remapped on the command line (``-r __ns:=/x``), or ''."""
    ros = args[args.index("--ros-args") + 1:] if "--ros-args" in args else []
    for i, a in enumerate(ros):
        if a in ("-r", "--remap") and i + 1 < len(ros) and ros[i + 1].startswith("__ns:="):
            return ros[i + 1].split(":=", 1)[1]
    return ""


LATCH_WAIT_S = 1.0
"""[s] How long the node listens for the graph's latched statuses before its first trial."""


def running_trial_end(runner) -> int | None:
    """The last sample of a trial the graph is still running when the node attaches (from
    trajectory_node's latched 'accepted' status: a coordinator killed mid-trial leaves
    it running to its end), or None: the first trial then waits for homing done after it."""
    acc = [st for _, st in list(runner.trial_statuses)
           if st.get("node") == "trajectory_node" and st.get("state") == "accepted"
           and isinstance(st.get("k0"), int) and isinstance(st.get("n"), int)]
    if not acc:
        return None
    end = acc[-1]["k0"] + acc[-1]["n"]
    return end if end > runner.k_now else None


def _plant_load(runner) -> str | None:
    """The load case plant_node simulates: its ``load``, else its plant config's
    robot.load, else robot.yaml's (None if plant_node does not answer: a real arm has no
    plant_node, its operator says the load)."""
    from rrr_kinematics.description import load_description
    from rrr_sim.plant_config import PlantConfig, PlantConfigError

    got = runner.remote_params("plant_node", prefixes=("load", "plant_config"))
    if "load" not in got:
        return None
    if got["load"]:
        return str(got["load"])
    try:
        cfg = PlantConfig.load(got.get("plant_config") or None)
        return load_description(cfg.robot.description, cfg.robot.load).load
    except (PlantConfigError, ValueError, OSError):
        return None


def main(args: list[str] | None = None) -> int:
    from rrr_bringup.signals import exit_code_of, install_signal_handlers
    from rrr_bringup.trial import TrialError, TrialRunner
    from rrr_common.params import ParameterError, declare
    from rrr_ilc.cli.learn import ConfigProblem, Learner, SessionOptions, open_session
    from rrr_ilc.learn_report import write_report

    args = list(sys.argv[1:] if args is None else args)
    ros_args = ["ilc_node", *args]
    install_signal_handlers()
    runner = None
    try:
        try:
            runner = TrialRunner(None, namespace=_namespace(args), name=NAME, progress=False,
                                 plots=False, ros_args=ros_args, parameter_services=True)
        except Exception as ex:  # malformed --ros-args, unreadable params file
            print(f"{NAME}: cannot start ROS: {ex}", file=sys.stderr)
            return EXIT_CONFIG
        log = runner.node.get_logger()
        try:
            p = declare(runner.node, _params())
        except ParameterError as ex:
            print(f"{NAME}: {ex}", file=sys.stderr)
            return EXIT_CONFIG
        runner.start_delay, runner.fault_timeout = p.start_delay, p.fault_timeout
        runner.homing_timeout = p.homing_timeout
        load = p.load or _plant_load(runner)
        if not load:
            print(f"{NAME}: plant_node does not answer on its parameter services: set the "
                  "arm's load case (-p load:=no_rod | rod | rod_payload)", file=sys.stderr)
            return EXIT_CONFIG
        params = runner.remote_params("trajectory_node")
        if not params:
            print(f"{NAME}: trajectory_node does not answer on its parameter services (is "
                  "the graph up, in this namespace and ROS_DOMAIN_ID?)", file=sys.stderr)
            return EXIT_CONFIG
        if params.get("type") != p.trajectory:
            log.info(f"trajectory_node type {params.get('type')!r} -> {p.trajectory!r}")
            runner.set_remote_params({"type": p.trajectory})
            params = runner.remote_params("trajectory_node")
        opts = SessionOptions(feedback=p.feedback, trajectory=p.trajectory, load=load,
                              gain=p.gain, guard_factor=p.guard_factor, settle=p.settle,
                              learn_from=p.learn_from, filters=p.filters or None)
        try:
            session, law, g, d_max, tau_max = open_session(Path(p.session_dir), opts, params,
                                                           p.resume)
        except ConfigProblem as ex:
            print(f"{NAME}: {ex}", file=sys.stderr)
            return EXIT_CONFIG
        time.sleep(LATCH_WAIT_S)
        end = running_trial_end(runner)
        if end is not None:
            log.warning(f"the graph is running a trial until sample {end} (plant at "
                        f"{runner.k_now}): the first trial waits for homing after it")
            runner.handback_k = end
        log.info(f"session {p.session_dir}: {p.trials} trials, {p.feedback}, {p.trajectory}, "
                 f"learning from the {p.learn_from} error" + (" (resumed)" if p.resume else ""))
        t0 = time.monotonic()
        learner = Learner(session, law, runner, vars(opts), d_max, tau_max, g,
                          say=lambda text: log.info(text))
        stop = learner.session(p.trials, p.repeat)
    except TrialError as ex:
        print(f"{NAME}: {ex}", file=sys.stderr)
        return EXIT_CONFIG if ex.code == 2 else EXIT_STOPPED
    except KeyboardInterrupt as ex:
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        print(f"{NAME}: interrupted ({ex or 'SIGINT'}); the session folder keeps every "
              "complete trial (continue with -p resume:=true)", file=sys.stderr)
        return exit_code_of(ex)
    finally:
        if runner is not None:
            runner.close()
    write_report(session.folder)
    print(f"[{NAME}] report: {session.folder}/report.md ({time.monotonic() - t0:.0f} s)",
          flush=True)
    if stop:
        print(f"{NAME}: stopped: {stop}", file=sys.stderr)
        return EXIT_STOPPED
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
