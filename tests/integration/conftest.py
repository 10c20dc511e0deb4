"""Fixtures for integration tests: real nodes as subprocesses over DDS on localhost.

``nodes`` starts console-script nodes (``.venv/bin/<exe>``; the test-only
``pd_test_node`` as ``python -m rrr_common.testing.pd_node``: it is not shipped) with
``--ros-args --params-file <file>`` (a given config file, e.g. a package's installed
``config/<node>.yaml`` from ``rrr_common.paths.config_path``, then a generated override
file), each in the test's own ROS namespace (``ns``), so tests and concurrent
test sessions on the same ROS_DOMAIN_ID (58, set by ./test) do not hear each other.
stdout and stderr go to ``out/test-logs/<test>/<node>.log``. Every process is stopped at
teardown (SIGTERM, then SIGKILL after a grace period), whatever the test did.
"""
from __future__ import annotations

import itertools
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent
LOG_ROOT = ROOT / "out" / "test-logs"
_ns_counter = itertools.count()
# Test-only nodes, not console scripts: started as `python -m <module>`.
MODULE_NODES = {"pd_test_node": "rrr_common.testing.pd_node"}


def pytest_collection_modifyitems(items):
    for item in items:
        if "tests/integration" in str(item.fspath):
            item.add_marker(pytest.mark.integration)


class NodeProcess:
    """One node process; ``log()`` is its captured stdout + stderr so far."""

    def __init__(self, exe: str, name: str, args: list[str], log_path: Path, env: dict,
                 cwd: Path = ROOT):
        self.exe, self.name, self.log_path = exe, name, log_path
        self._log_file = open(log_path, "wb")
        self.args = args
        self.proc = subprocess.Popen(args, stdout=self._log_file, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, env=env, cwd=cwd)
        self.t_start = time.monotonic()

    @property
    def returncode(self) -> int | None:
        return self.proc.poll()

    def wait(self, timeout: float) -> int:
        """Exit code; fails the test (with the log tail) if the node does not exit in time."""
        try:
            return self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            pytest.fail(f"{self.name} did not exit within {timeout} s; log {self.log_path}:\n"
                        + self.log()[-3000:])

    def log(self) -> str:
        if not self._log_file.closed:
            self._log_file.flush()
        return self.log_path.read_text(errors="replace")

    def signal(self, sig: int) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)

    def stop(self, grace: float = 5.0) -> int | None:
        """SIGTERM, then SIGKILL after ``grace`` seconds; returns the exit code."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=grace)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5.0)
        if not self._log_file.closed:
            self._log_file.close()
        return self.proc.returncode

    def status(self) -> dict | None:
        """The last JSON status line the node logged ("finished at sample N: {...}")."""
        found = None
        for line in self.log().splitlines():
            if "finished at sample" in line and "{" in line:
                found = json.loads(line[line.index("{"):])
        return found


class Nodes:
    """Factory of node processes for one test (see module doc)."""

    def __init__(self, test_name: str, ns: str):
        self.ns = ns
        self.dir = LOG_ROOT / re.sub(r"[^\w.-]+", "_", test_name)
        self.dir.mkdir(parents=True, exist_ok=True)
        for old in self.dir.glob("*"):
            old.unlink()
        self.procs: list[NodeProcess] = []
        self.env = dict(os.environ)
        self.env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        self.env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
        self.env["PYTHONUNBUFFERED"] = "1"
        self.env["RCUTILS_COLORIZED_OUTPUT"] = "0"

    def start(self, exe: str, params: dict | None = None, name: str | None = None,
              config: str | None = None, extra: list[str] = (),
              cwd: Path = ROOT) -> NodeProcess:
        """Start ``exe`` (a console script, or one of MODULE_NODES) as node ``name``
        (default ``exe``).

        ``config``: a params file given first (None: the node's declared defaults).
        ``params``: overrides, written to ``<log dir>/<name>.params.yaml`` (key
        ``/**/<name>``) and given after the config file, so they win. ``cwd``: its
        working directory.
        """
        name = name or exe
        cmd = [sys.executable, "-m", MODULE_NODES[exe]] if exe in MODULE_NODES else [str(BIN / exe)]
        args = [*cmd, "--ros-args", "-r", f"__ns:={self.ns}"]
        if name != exe:
            args += ["-r", f"__node:={name}"]
        if config:
            args += ["--params-file", str(config)]
        if params:
            pfile = self.dir / f"{name}.params.yaml"
            pfile.write_text(yaml.safe_dump({f"/**/{name}": {"ros__parameters": params}}))
            args += ["--params-file", str(pfile)]
        args += list(extra)
        proc = NodeProcess(exe, name, args, self.dir / f"{name}.log", self.env, cwd)
        self.procs.append(proc)
        return proc

    def stop_all(self) -> None:
        for p in reversed(self.procs):
            p.stop()


@pytest.fixture
def ns(request) -> str:
    """A ROS namespace unique to this test (and this pytest process)."""
    return f"/it{os.getpid()}_{next(_ns_counter)}"


@pytest.fixture
def nodes(request, ns):
    n = Nodes(request.node.name, ns)
    try:
        yield n
    finally:
        n.stop_all()
