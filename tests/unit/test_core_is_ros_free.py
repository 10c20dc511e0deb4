"""Core modules never import rclpy (docs/development.md): every module of every src/rrr_*
package, except ``*_node`` modules and the ROS-plumbing packages rrr_common and rrr_bringup,
is imported in a fresh interpreter, which must not end up with rclpy in sys.modules.

Modules are discovered by globbing, so files added later are covered automatically.
"""
from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
ROS_PACKAGES = {"rrr_common", "rrr_bringup"}
ROS_SUBPACKAGES = {("rrr_ilc", "cli")}   # (package, sub-package) of commands
# Wall-clock limit of the import checker [s]: only there to end a hung run with a message;
# ~30x the slowest run measured under load (see modules_importing_rclpy).
CHECKER_TIMEOUT = 300

# Imports each module in turn (in a fresh interpreter); after each import, records whether
# rclpy is now loaded, so the first module that pulls it in (itself or through its imports)
# is the one named.
CHECKER = textwrap.dedent("""
    import importlib, json, sys, traceback
    result = {}
    for name in sys.argv[1:]:
        before = 'rclpy' in sys.modules
        try:
            importlib.import_module(name)
            err = None
        except BaseException:
            err = traceback.format_exc(limit=3)
        result[name] = {'rclpy': (not before) and 'rclpy' in sys.modules, 'error': err}
    print(json.dumps(result))
""")


def core_modules(src: Path = ROOT / "src") -> list[str]:
    """Dotted names of the core modules under src/*/rrr_*/ (recursively)."""
    names = []
    for path in sorted(src.glob("*/rrr_*/**/*.py")):
        pkg_dir = path.relative_to(src).parts[1]
        if not pkg_dir.isidentifier() or pkg_dir in ROS_PACKAGES:  # skips *.egg-info
            continue
        rel = path.relative_to(src / path.relative_to(src).parts[0]).with_suffix("")
        parts = list(rel.parts)
        if not all(p.isidentifier() for p in parts):
            continue
        if parts[-1].endswith("_node") or tuple(parts[:2]) in ROS_SUBPACKAGES:
            continue
        if parts[-1] == "__init__":
            parts = parts[:-1]
        names.append(".".join(parts))
    return names


def modules_importing_rclpy(names: list[str], extra_path: list[str] = ()) -> tuple[list, dict]:
    env_path = [str(p) for p in extra_path]
    code = "import sys; sys.path[:0] = %r\n" % env_path + CHECKER
    # CHECKER_TIMEOUT is a hang guard, not a speed requirement: the import of all core modules
    # took 0.8-1.7 s on a 2-core VM busy with other test runs (load ~3) and 1.7-8.9 s with 2
    # more CPU hogs next to it.
    try:
        proc = subprocess.run([sys.executable, "-c", code, *names], capture_output=True,
                              text=True, timeout=CHECKER_TIMEOUT, cwd=ROOT)
    except subprocess.TimeoutExpired as exc:
        err = exc.stderr.decode(errors="replace") if isinstance(exc.stderr, bytes) else exc.stderr
        pytest.fail(f"import checker still running after {CHECKER_TIMEOUT} s (a module that "
                    f"blocks or waits at import?); its stderr so far:\n{err or ''}")
    assert proc.returncode == 0, f"import checker crashed:\n{proc.stderr}"
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    offenders = [n for n, r in result.items() if r["rclpy"]]
    errors = {n: r["error"] for n, r in result.items() if r["error"]}
    return offenders, errors


def test_discovery_finds_the_core_modules():
    names = core_modules()
    assert "rrr_kinematics" in names
    assert "rrr_kinematics.kinematics" in names
    assert "rrr_kinematics.description" in names
    assert not any(n.split(".")[0] in ROS_PACKAGES for n in names)
    assert not any(n.endswith("_node") for n in names)


def test_core_modules_do_not_import_rclpy():
    names = core_modules()
    offenders, errors = modules_importing_rclpy(names)
    assert not errors, "core modules that fail to import:\n" + "\n".join(
        f"{n}:\n{e}" for n, e in errors.items())
    assert not offenders, f"core modules that import rclpy (directly or indirectly): {offenders}"


def test_checker_catches_an_rclpy_import(tmp_path):
    """The check can fail: a core module that imports (a stand-in) rclpy is reported, and
    node modules are excluded from discovery."""
    pkg = tmp_path / "src" / "rrr_fake" / "rrr_fake"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "clean.py").write_text("import math\n")
    (pkg / "dirty.py").write_text("import rclpy\n")
    (pkg / "thing_node.py").write_text("import rclpy\n")
    (pkg / "sub").mkdir()
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "sub" / "deep.py").write_text("from rrr_fake import dirty\n")
    fake_ros = tmp_path / "fake_ros"
    (fake_ros / "rclpy").mkdir(parents=True)
    (fake_ros / "rclpy" / "__init__.py").write_text("")
    names = core_modules(tmp_path / "src")
    assert names == ["rrr_fake", "rrr_fake.clean", "rrr_fake.dirty", "rrr_fake.sub",
                     "rrr_fake.sub.deep"]
    offenders, errors = modules_importing_rclpy(names, [fake_ros, tmp_path / "src" / "rrr_fake"])
    assert not errors
    assert offenders == ["rrr_fake.dirty"]
    offenders, _ = modules_importing_rclpy(["rrr_fake.sub.deep"],
                                           [fake_ros, tmp_path / "src" / "rrr_fake"])
    assert offenders == ["rrr_fake.sub.deep"]


if __name__ == "__main__":
    print("\n".join(core_modules()))
    sys.exit(pytest.main([__file__]))
