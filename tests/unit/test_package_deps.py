"""Every src/*/package.xml declares what its package uses, and nothing else (issue #9).

What a package uses: every import in its Python files (``ast``, top-level module names,
lazy imports inside functions included) and every ``package://<pkg>/`` reference in its
config files (rrr_bringup's bringup.yaml starts the other packages' nodes with their
params files). Each used module maps to a package.xml key: the standard library
(``sys.stdlib_module_names``) and the package itself to none, other ``rrr_*`` packages
to themselves, everything else through :data:`IMPORT_KEYS` (a module missing there is an
error: add its rosdep key). A runtime use needs ``exec_depend`` (or ``depend``); a
declared runtime key that nothing uses is an error too (so rrr_ilc stays honest).

Also: package.xml basics of format 3 (name = directory, version, description,
maintainer with e-mail, license, build_type ament_python), setup.py's console scripts
point at an existing ``module:function`` (none into a ``testing`` module: the test-only
PD node is not shipped), and setup.py installs every config file to share/<pkg>/config.
The checkers take the source root, so a fake package in tmp_path shows that they fail.
"""
from __future__ import annotations

import ast
import re
import sys
import warnings
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SRC = ROOT / "src"

#: import name -> package.xml key (rosdep key or ROS package). Where rosdep has no key,
#: the package.xml says so in a comment next to the key it declares.
IMPORT_KEYS = {
    "numpy": "python3-numpy",
    "scipy": "python3-scipy",
    "yaml": "python3-yaml",
    "matplotlib": "python3-matplotlib",
    "pinocchio": "pinocchio",                    # ROS package ros-jazzy-pinocchio (pip: pin)
    "control": "python-control-pip",             # rosdep pip keys (rosdistro python.yaml)
    "slycot": "python-slycot-pip",
    "rosbags": "python3-rosbags-pip",
    "HersheyFonts": "python3-hershey-fonts-pip",  # no rosdep key (see its package.xml)
    "pytest": "python3-pytest",
    **{m: m for m in ("rclpy", "ament_index_python", "builtin_interfaces", "rcl_interfaces",
                      "rosgraph_msgs", "sensor_msgs", "std_msgs", "diagnostic_msgs")},
}
#: test_depend keys the workspace tests need (they live in tests/, not in a package)
TEST_KEYS = {"python3-pytest"}
RUNTIME_TAGS = ("exec_depend", "depend")
DEPEND_TAGS = ("depend", "build_depend", "build_export_depend", "buildtool_depend",
               "buildtool_export_depend", "exec_depend", "test_depend", "doc_depend")
#: undeclared uses another part of issue #9 removes (reported, not failed, while present):
#: (package, key) -> why
PENDING: dict = {}
"""(package, key) pairs still imported without being declared, each with the issue that
removes the import: reported, not failed (empty: rrr_control no longer imports rrr_sim)."""
PACKAGE_URL = re.compile(r"package://([A-Za-z0-9_]+)/")


@dataclass(frozen=True)
class Use:
    file: Path
    line: int
    module: str          # top-level import name, or the package of a package:// reference
    key: str | None      # package.xml key; None: stdlib or own package


def packages(src: Path = SRC) -> list[Path]:
    return sorted(p for p in src.iterdir() if (p / "package.xml").is_file())


def key_of(module: str, package: str) -> str | None:
    if module in sys.stdlib_module_names or module == package or module == "__future__":
        return None
    if module.startswith("rrr_"):
        return module
    return IMPORT_KEYS.get(module, f"?{module}")


def uses(pkg_dir: Path) -> list[Use]:
    """Every import of the package's Python files and package:// reference of its configs."""
    name = pkg_dir.name
    out = []
    for path in sorted((pkg_dir / name).rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                mods = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                mods = [node.module]
            else:
                continue
            for m in mods:
                top = m.split(".")[0]
                out.append(Use(path, node.lineno, top, key_of(top, name)))
    for path in sorted((pkg_dir / name).rglob("config/*.yaml")):
        for i, line in enumerate(path.read_text().splitlines(), 1):
            for m in PACKAGE_URL.findall(line):
                out.append(Use(path, i, m, None if m == name else m))
    return out


def declared(pkg_dir: Path) -> dict[str, set[str]]:
    """{tag: keys} of the package.xml's dependency tags."""
    root = ET.parse(pkg_dir / "package.xml").getroot()
    out: dict[str, set[str]] = {t: set() for t in DEPEND_TAGS}
    for el in root:
        if el.tag in out:
            out[el.tag].add((el.text or "").strip())
    return out


def dependency_problems(src: Path = SRC) -> tuple[list[str], list[str]]:
    """(problems, pending reports) over every package under ``src``."""
    problems, pending = [], []
    for pkg in packages(src):
        dec = declared(pkg)
        runtime = set().union(*(dec[t] for t in RUNTIME_TAGS))
        used = set()
        for u in uses(pkg):
            if u.key is None:
                continue
            where = f"{pkg.name}: {u.file.relative_to(src.parent)}:{u.line}"
            if u.key.startswith("?"):
                problems.append(f"{where}: import {u.module} has no package.xml key in "
                                "IMPORT_KEYS (add its rosdep key there and to package.xml)")
                continue
            used.add(u.key)
            if u.key not in runtime:
                msg = (f"{where}: uses {u.module} but {pkg.name}/package.xml has no "
                       f"<exec_depend>{u.key}</exec_depend>")
                (pending if (pkg.name, u.key) in PENDING else problems).append(msg)
        for key in sorted(runtime - used):
            problems.append(f"{pkg.name}: package.xml declares {key} but no file of the "
                            "package imports it (nor names it as package://)")
        for key in sorted(dec["test_depend"] - TEST_KEYS):
            problems.append(f"{pkg.name}: test_depend {key}: not a test tool of the workspace")
        for tag in ("build_depend", "buildtool_depend"):
            for key in sorted(dec[tag]):
                problems.append(f"{pkg.name}: <{tag}>{key}: an ament_python package builds "
                                "with setuptools only (runtime imports are exec_depend)")
    return problems, pending


def test_every_package_declares_what_it_uses_and_nothing_else():
    problems, pending = dependency_problems()
    for p in pending:
        warnings.warn(f"pending (another part of issue #9): {p}")
    assert not problems, "\n".join(problems)


def dependency_cycle(src: Path = SRC) -> list[str]:
    """A cycle of runtime dependencies among the workspace's packages (colcon cannot order
    them: "Unable to order packages topologically"), as [a, b, ..., a], or []."""
    deps = {}
    names = {p.name for p in packages(src)}
    for pkg in packages(src):
        dec = declared(pkg)
        deps[pkg.name] = sorted(set().union(*(dec[t] for t in RUNTIME_TAGS)) & names)
    state: dict[str, int] = {}

    def visit(n, path):
        state[n] = 1
        for d in deps[n]:
            if state.get(d) == 1:
                return path[path.index(d):] + [d] if d in path else path + [d]
            if d not in state:
                c = visit(d, path + [d])
                if c:
                    return c
        state[n] = 2
        return []

    for n in sorted(deps):
        if n not in state:
            c = visit(n, [n])
            if c:
                return c
    return []


def test_no_dependency_cycle_between_the_packages():
    cycle = dependency_cycle()
    assert not cycle, "runtime dependency cycle: " + " -> ".join(cycle)


def test_the_cycle_check_can_fail(tmp_path):
    src = tmp_path / "src"
    _fake_package(src, "rrr_a", ["rrr_b"], {"__init__.py": ""})
    _fake_package(src, "rrr_b", ["rrr_c"], {"__init__.py": ""})
    _fake_package(src, "rrr_c", ["rrr_a"], {"__init__.py": ""})
    assert dependency_cycle(src) == ["rrr_a", "rrr_b", "rrr_c", "rrr_a"]


def test_pending_entries_are_still_needed():
    """A PENDING entry goes once its import is gone (or it hides nothing)."""
    _, pending = dependency_problems()
    for (pkg, key), why in PENDING.items():
        assert any(p.startswith(f"{pkg}: ") and f"<exec_depend>{key}<" in p
                   for p in pending), (f"{pkg} no longer uses {key} undeclared ({why}): "
                                       "remove it from PENDING")


def test_imports_are_found_everywhere_including_lazy_ones():
    """The known imports of the real packages are seen (module level, in functions)."""
    found = {(u.file.name, u.module) for u in uses(SRC / "rrr_control")}
    assert ("__init__.py", "control") in found and ("synthesis.py", "slycot") in found
    found = {(u.file.name, u.module) for u in uses(SRC / "rrr_bringup")}
    assert ("analysis.py", "rosbags") in found and ("trial.py", "std_msgs") in found
    assert ("bringup.yaml", "rrr_sim") in found   # package:// of plant_node's params file


def _fake_package(src: Path, name: str, deps: list[str], files: dict[str, str]) -> None:
    pkg = src / name
    (pkg / name).mkdir(parents=True)
    body = "".join(f"  <exec_depend>{d}</exec_depend>\n" for d in deps)
    (pkg / "package.xml").write_text(
        f'<?xml version="1.0"?>\n<package format="3">\n  <name>{name}</name>\n'
        "  <version>0.1.0</version>\n  <description>d</description>\n"
        '  <maintainer email="m@x.invalid">m</maintainer>\n  <license>Apache-2.0</license>\n'
        f"{body}  <export>\n    <build_type>ament_python</build_type>\n  </export>\n"
        "</package>\n")
    for rel, text in files.items():
        (pkg / name / rel).parent.mkdir(parents=True, exist_ok=True)
        (pkg / name / rel).write_text(text)


def test_the_check_can_fail(tmp_path):
    """Undeclared (also lazy, and package://), unknown and unused dependencies are named
    with package, file, line and module."""
    src = tmp_path / "src"
    _fake_package(src, "rrr_fake", ["python3-yaml", "rrr_other"], {
        "__init__.py": "import os\nimport yaml\nfrom . import core\n",
        "core.py": "def f():\n    import numpy as np\n    from scipy import linalg\n",
        "odd.py": "import not_a_known_module\n",
        "config/graph.yaml": "a: package://rrr_sim/config/x.yaml\nb: package://rrr_fake/y\n",
    })
    problems, _ = dependency_problems(src)
    text = "\n".join(problems)
    assert "rrr_fake: src/rrr_fake/rrr_fake/core.py:2: uses numpy but" in text
    assert "<exec_depend>python3-numpy</exec_depend>" in text
    assert "core.py:3: uses scipy" in text
    assert "rrr_fake/config/graph.yaml:1: uses rrr_sim" in text
    assert "odd.py:1: import not_a_known_module has no package.xml key" in text
    assert "declares rrr_other but no file of the package imports it" in text
    assert "yaml" not in text.replace("graph.yaml", "")      # declared and used
    assert "uses os" not in text and "rrr_fake/y" not in text and "uses rrr_fake" not in text
    assert len(problems) == 5, text


# --- package.xml and setup.py ---------------------------------------------------------------
def _setup_kwargs(pkg: Path, monkeypatch) -> dict:
    """The keyword arguments setup.py passes to setuptools.setup (run in its directory,
    as colcon and pip do)."""
    import runpy

    import setuptools
    got = {}
    monkeypatch.chdir(pkg)
    monkeypatch.setattr(setuptools, "setup", lambda **kw: got.update(kw))
    runpy.run_path(str(pkg / "setup.py"), run_name="__main__")
    return got


@pytest.mark.parametrize("pkg", packages(), ids=lambda p: p.name)
def test_package_xml_is_a_valid_format_3_ament_python_manifest(pkg):
    text = (pkg / "package.xml").read_text()
    root = ET.fromstring(text.encode())
    assert root.tag == "package" and root.get("format") == "3"
    assert 'schematypens="http://www.w3.org/2001/XMLSchema"' in text   # the xml-model line
    one = {t: root.findall(t) for t in ("name", "version", "description")}
    assert all(len(v) == 1 for v in one.values()), {t: len(v) for t, v in one.items()}
    assert one["name"][0].text == pkg.name
    assert re.fullmatch(r"\d+\.\d+\.\d+", one["version"][0].text)
    assert (one["description"][0].text or "").strip()
    maint = root.findall("maintainer")
    assert maint and all(m.get("email") and "@" in m.get("email") and (m.text or "").strip()
                         for m in maint)
    assert all((lic.text or "").strip() for lic in root.findall("license")) and \
        root.findall("license")
    assert [b.text for b in root.findall("export/build_type")] == ["ament_python"]
    known = {"name", "version", "description", "maintainer", "license", "url", "author",
             "export", *DEPEND_TAGS}
    assert not {el.tag for el in root} - known, {el.tag for el in root} - known


@pytest.mark.parametrize("pkg", packages(), ids=lambda p: p.name)
def test_setup_py_console_scripts_config_files_and_version(pkg, monkeypatch):
    kw = _setup_kwargs(pkg, monkeypatch)
    xml = ET.parse(pkg / "package.xml").getroot()
    assert kw["name"] == pkg.name and kw["version"] == xml.findtext("version")
    for spec in kw.get("entry_points", {}).get("console_scripts", []):
        script, target = (s.strip() for s in spec.split("="))
        module, func = target.split(":")
        assert module.split(".")[0] == pkg.name, spec
        assert ".testing" not in module, f"{spec}: test-only code is not shipped as a script"
        path = pkg / (module.replace(".", "/") + ".py")
        assert path.is_file(), f"{spec}: no {path}"
        tree = ast.parse(path.read_text())
        assert any(isinstance(n, ast.FunctionDef) and n.name == func for n in tree.body), \
            f"{spec}: {path.name} defines no top-level {func}()"
    data = dict(kw["data_files"])
    assert data["share/ament_index/resource_index/packages"] == ["resource/" + pkg.name]
    assert (pkg / "resource" / pkg.name).is_file()
    assert data["share/" + pkg.name] == ["package.xml"]
    configs = sorted(p.relative_to(pkg).as_posix() for p in (pkg / pkg.name / "config").glob("*")
                     if p.is_file())
    assert sorted(data.get(f"share/{pkg.name}/config", [])) == configs
    patterns = kw["package_data"][pkg.name]
    for c in configs:
        assert any(Path(c).relative_to(pkg.name).match(p) for p in patterns), (c, patterns)


def test_pd_test_node_is_not_a_console_script():
    from importlib.metadata import entry_points
    names = {ep.name for ep in entry_points(group="console_scripts")}
    assert "rrr-container" in names and "plant_node" in names   # the installed ones are seen
    assert "pd_test_node" not in names
