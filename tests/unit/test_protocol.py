"""rrr_common.protocol: the schedule logic, and that its constants have no second home.

The shared constants (Ts, joint names, load cases, plant modes, owner and feedback ids) are defined
once, in rrr_common.protocol; every other module (src, tests, bench) imports them. The
check reads every file's syntax tree: a module-level assignment of one of those names, a
literal ``Ts = 1e-3`` anywhere (also as a parameter default), or one of their literal
values (the load-case or joint-name tuple, the owner or feedback name tables) outside
protocol.py fails.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

from rrr_common import protocol as P
from rrr_common.protocol import (OWNER_CONTROLLER, OWNER_HOMING, OWNER_NONE, ProtocolError,
                                 Schedule)

ROOT = Path(__file__).resolve().parents[2]
HOME = ROOT / "src" / "rrr_common" / "rrr_common" / "protocol.py"
NAMES = {"Ts", "TS", "JOINT_NAMES", "LOAD_CASES", "OWNER_NONE", "OWNER_HOMING",
         "OWNER_CONTROLLER", "OWNER_NAMES", "OWNERS", "FEEDBACK_PD", "FEEDBACK_HINF",
         "FEEDBACK_TORQUE_PD",
         "FEEDBACK_NAMES", "FEEDBACK_IDS", "NS_PER_SAMPLE", "PLANT_MODES", "MODES"}
VALUES = [P.JOINT_NAMES, P.LOAD_CASES, ("", *P.LOAD_CASES), P.OWNER_NAMES, P.FEEDBACK_NAMES,
          P.FEEDBACK_IDS, P.PLANT_MODES]


def _literal(node):
    try:
        return ast.literal_eval(node)
    except (ValueError, TypeError, SyntaxError, MemoryError, RecursionError):
        return None


def _same(v, ref) -> bool:
    if isinstance(ref, tuple):
        return isinstance(v, (tuple, list)) and tuple(v) == ref
    return isinstance(v, dict) and v == ref


def second_homes(source: str, where: str = "<src>") -> list[str]:
    """Where ``source`` defines a shared constant again: 'file:line what'."""
    tree = ast.parse(source)
    out = []
    for node in tree.body:  # module level: any assignment of a protocol name
        targets = (node.targets if isinstance(node, ast.Assign) else
                   [node.target] if isinstance(node, ast.AnnAssign) else [])
        for t in targets:
            for n in ast.walk(t):
                if isinstance(n, ast.Name) and n.id in NAMES:
                    out.append(f"{where}:{node.lineno} assigns {n.id}")
    for node in ast.walk(tree):
        if isinstance(node, ast.Assign) and node not in tree.body:
            v = _literal(node.value)
            for t in node.targets:
                if isinstance(t, ast.Name) and t.id in NAMES and v is not None:
                    out.append(f"{where}:{node.lineno} assigns {t.id} = {v!r}")
        elif isinstance(node, ast.arguments):
            args = node.posonlyargs + node.args
            pairs = list(zip(args[len(args) - len(node.defaults):], node.defaults))
            pairs += [(a, d) for a, d in zip(node.kwonlyargs, node.kw_defaults) if d]
            for a, d in pairs:
                if a.arg in NAMES and isinstance(_literal(d), (int, float)):
                    out.append(f"{where}:{d.lineno} default {a.arg} = {_literal(d)!r}")
        elif isinstance(node, (ast.Tuple, ast.List, ast.Dict)):
            v = _literal(node)
            if v is not None and any(_same(v, ref) for ref in VALUES):
                out.append(f"{where}:{node.lineno} literal {v!r}")
    return out


def python_files() -> list[Path]:
    files = []
    for top in ("src", "tests", "bench", "scripts"):
        files += [p for p in (ROOT / top).rglob("*.py")
                  if ".egg-info" not in str(p) and "/build/" not in str(p)]
    return sorted(files)


def test_shared_constants_have_one_home():
    found = []
    for path in python_files():
        if path in (HOME, Path(__file__).resolve()):  # the home, and this test's own cases
            continue
        found += second_homes(path.read_text(), str(path.relative_to(ROOT)))
    assert not found, ("shared constants defined outside rrr_common/protocol.py (import "
                       "them from there):\n" + "\n".join(found))


@pytest.mark.parametrize("source", [
    "Ts = 1e-3\n",
    "TS: float = 0.001\n",
    "from rrr_control import hinf\nTs = hinf.Ts\n",
    "LOADS = ('', 'no_rod', 'rod', 'rod_payload')\n",
    "def f():\n    x = ['joint1', 'joint2', 'joint3']\n",
    "OWNER_NONE, OWNER_HOMING, OWNER_CONTROLLER = 0, 1, 2\n",
    "FEEDBACK = {'pd': 0, 'hinf': 1, 'torque_pd': 2}\n",
    "NAMES = {0: 'none', 1: 'homing', 2: 'controller'}\n",
    "def f(Ts=1e-3):\n    pass\n",
    "class A:\n    def __init__(self, *, Ts: float = 1e-3):\n        pass\n",
    "def f():\n    Ts = 1e-3\n",
])
def test_checker_finds_a_second_home(source):
    assert second_homes(source)


def test_checker_accepts_uses():
    src = ("from rrr_common.protocol import Ts, LOAD_CASES\n"
           "def f(Ts: float = Ts):\n    dt = self.Ts\n    Ts = self.Ts\n"
           "    return [c for c in LOAD_CASES if c != 'rod']\n")
    assert second_homes(src) == []


def test_the_home_defines_them_and_topics_re_exports_them():
    assert P.Ts == 1e-3 and P.JOINT_NAMES == ("joint1", "joint2", "joint3")
    assert (OWNER_NONE, OWNER_HOMING, OWNER_CONTROLLER) == (0, 1, 2)
    assert P.FEEDBACK_IDS == {"pd": 0, "hinf": 1, "torque_pd": 2}
    from rrr_common import topics as T
    assert T.Ts is P.Ts and T.JOINT_NAMES is P.JOINT_NAMES and T.LOAD_CASES is P.LOAD_CASES


def test_protocol_and_cdr_are_ros_free():
    """The cores, the recorder and the bag analysis import them without ROS."""
    from test_core_is_ros_free import modules_importing_rclpy
    offenders, errors = modules_importing_rclpy(["rrr_common.protocol", "rrr_common.cdr",
                                                 "rrr_bringup.recorder",
                                                 "rrr_bringup.analysis"])
    assert not errors and offenders == []


# --------------------------------------------------------------------------- Schedule
def test_schedule_owner_of_sample():
    s = Schedule()
    assert s.owner(0) == OWNER_NONE
    s.add(0, 1)
    s.add(500, 2)
    s.add(2000, 1)
    assert [s.owner(k) for k in (0, 499, 500, 1999, 2000, 10**6)] == [1, 1, 2, 2, 1, 1]
    s.add(500, 0)  # same k_from: the later entry wins
    assert s.owner(700) == 0
    s.add(500, 2.0)  # an owner id from a Float64MultiArray
    assert s.owner(700) == 2 and isinstance(s.owner(700), int)
    s.prune(1000)
    assert s.k_from == [500, 2000] and s.owner(1000) == 2
    with pytest.raises(ProtocolError, match="owner = 7 is not one of"):
        s.add(10, 7)
    with pytest.raises(ProtocolError, match="owner = 1.5"):
        s.add(10, 1.5)
    assert s.k_from == [500, 2000], "a refused entry changes nothing"


def test_schedule_initial_entries_and_has_entry_between():
    s = Schedule([(0, OWNER_HOMING), (100, OWNER_CONTROLLER)])
    assert s.owner(0) == OWNER_HOMING and s.owner(100) == OWNER_CONTROLLER
    assert s.has_entry_between(0, 100) and s.has_entry_between(99, 100)
    assert not s.has_entry_between(100, 10**6) and not s.has_entry_between(-5, -1)
    assert s.has_entry_between(-1, 0)


@pytest.mark.parametrize("k_from, owner, k_now, answered, revisits, late", [
    (5, OWNER_HOMING, 10, False, True, True),          # k_from passed: late for anyone
    (10, OWNER_HOMING, 10, True, True, True),          # current sample already answered
    (10, OWNER_HOMING, 10, False, True, False),        # homing answers it now: in time
    (10, OWNER_CONTROLLER, 10, False, False, True),    # the controller let it pass
    (10, OWNER_HOMING, 10, False, False, False),       # another owner, unanswered: in time
    (11, OWNER_CONTROLLER, 10, True, False, False),    # a future sample: in time
    (0, OWNER_HOMING, -1, False, False, False),        # before the first sample
])
def test_schedule_late_entries(k_from, owner, k_now, answered, revisits, late):
    me = OWNER_HOMING if revisits else OWNER_CONTROLLER
    assert Schedule.late(k_from, owner, k_now, answered, me, revisits) is late
