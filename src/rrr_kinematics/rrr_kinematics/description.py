"""Robot description: the DH table and inertials from one YAML file, the URDF made from it.

Everything that knows the arm's geometry reads it from here (docs/method.md §2.2); the URDF is
generated, never edited by hand, so kinematics, pinocchio and RViz see the same robot.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml
from rrr_common.paths import config_path
from rrr_common.protocol import JOINT_NAMES, LOAD_CASES


class DescriptionError(ValueError):
    """The robot description file is malformed; the message names the file and the key."""


def default_description_path() -> Path:
    """The packaged robot.yaml (rrr_common.paths: ROS share or the package, any cwd)."""
    return config_path("rrr_kinematics", "robot.yaml", must_exist=False)


@dataclass(frozen=True)
class Part:
    name: str
    mass: float
    com: np.ndarray
    inertia: np.ndarray  # (3, 3) about the com, in the link frame
    loads: tuple[str, ...] = LOAD_CASES


@dataclass(frozen=True)
class RobotDescription:
    """Geometry, limits and inertials of the arm (SI units, radians)."""

    alpha: np.ndarray
    a: np.ndarray
    d: np.ndarray
    joints: tuple[str, ...]
    tau_max: np.ndarray
    home: np.ndarray
    f_c: np.ndarray
    b: np.ndarray
    links: tuple[tuple[Part, ...], ...]
    load: str = "rod"
    source: str = ""
    extra: dict = field(default_factory=dict)

    @property
    def o(self) -> float:
        """Lateral offset d2 + d3 of the tip from the joint-1 axis (docs/method.md §2.2)."""
        return float(self.d[1] + self.d[2])

    def with_load(self, load: str) -> "RobotDescription":
        if load not in LOAD_CASES:
            raise DescriptionError(f"load case {load!r} is not one of {LOAD_CASES}")
        return RobotDescription(**{**self.__dict__, "load": load})

    def link_inertial(self, i: int, load: str | None = None) -> tuple[float, np.ndarray, np.ndarray]:
        """(mass, com, inertia about com) of link i (0-based) for a load case: parts summed."""
        load = load or self.load
        parts = [p for p in self.links[i] if load in p.loads]
        m = sum(p.mass for p in parts)
        if m <= 0:
            return 0.0, np.zeros(3), np.zeros((3, 3))
        c = sum(p.mass * p.com for p in parts) / m
        inertia = np.zeros((3, 3))
        for p in parts:  # parallel-axis theorem to the common com
            r = p.com - c
            inertia += p.inertia + p.mass * (r @ r * np.eye(3) - np.outer(r, r))
        return m, c, inertia


def _vec(doc: dict, key: str, src: str, n: int = 3) -> np.ndarray:
    try:
        v = np.asarray(doc[key], dtype=float)
    except KeyError:
        raise DescriptionError(f"{src}: missing key '{key}'") from None
    except (TypeError, ValueError):
        raise DescriptionError(f"{src}: '{key}' must be a list of {n} numbers") from None
    if v.shape != (n,) or not np.all(np.isfinite(v)):
        raise DescriptionError(f"{src}: '{key}' must be a list of {n} finite numbers, got {doc[key]!r}")
    return v


def _inertia(v, where: str) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    if v.shape != (6,):
        raise DescriptionError(f"{where}: inertia must be [ixx, iyy, izz, ixy, ixz, iyz]")
    ixx, iyy, izz, ixy, ixz, iyz = v
    inertia = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    if np.any(np.linalg.eigvalsh(inertia) < -1e-12):
        raise DescriptionError(f"{where}: inertia is not positive semi-definite")
    return inertia


def read_yaml(path: str | Path, what: str, error=None):
    """Parse a YAML file; a missing/unreadable file or bad YAML raises ``error`` (default
    DescriptionError) naming ``what`` and the path. Shared by every package's config loader."""
    error = error or DescriptionError
    path = Path(path)
    try:
        return yaml.safe_load(path.read_text())
    except OSError as exc:
        raise error(f"cannot read {what} {path}: {exc}") from None
    except yaml.YAMLError as exc:
        raise error(f"{path}: not valid YAML: {exc}") from None


def load_description(path: str | Path | None = None, load: str | None = None) -> RobotDescription:
    """Read robot.yaml (default: the packaged one). ``load`` overrides the file's load case."""
    path = Path(path) if path else default_description_path()
    src = str(path)
    doc = read_yaml(path, "robot description")
    if not isinstance(doc, dict):
        raise DescriptionError(f"{src}: top level must be a mapping")
    dh = doc.get("dh")
    if not isinstance(dh, dict):
        raise DescriptionError(f"{src}: missing mapping 'dh'")
    fr = doc.get("friction", {})
    links = []
    for i in range(3):
        key = f"link{i + 1}"
        parts = []
        for j, p in enumerate(doc.get("links", {}).get(key, [])):
            where = f"{src}: links.{key}[{j}]"
            try:
                mass = float(p["mass"])
                com = np.asarray(p["com"], dtype=float).reshape(3)
            except (KeyError, TypeError, ValueError):
                raise DescriptionError(f"{where}: needs mass and com [x, y, z]") from None
            if mass < 0:
                raise DescriptionError(f"{where}: mass must be >= 0")
            loads = tuple(p.get("loads", LOAD_CASES))
            bad = set(loads) - set(LOAD_CASES)
            if bad:
                raise DescriptionError(f"{where}: unknown load case(s) {sorted(bad)}")
            parts.append(Part(str(p.get("name", f"{key}_{j}")), mass, com,
                              _inertia(p.get("inertia", [0] * 6), where), loads))
        links.append(tuple(parts))
    desc = RobotDescription(
        alpha=_vec(dh, "alpha", src + ": dh"),
        a=_vec(dh, "a", src + ": dh"),
        d=_vec(dh, "d", src + ": dh"),
        joints=tuple(doc.get("joints", list(JOINT_NAMES))),
        tau_max=_vec(doc, "tau_max", src),
        home=_vec(doc, "home", src),
        f_c=_vec(fr, "f_c", src + ": friction"),
        b=_vec(fr, "b", src + ": friction"),
        links=tuple(links),
        load=str(doc.get("load", "rod")),
        source=src,
        extra={k: v for k, v in doc.items() if k not in {"dh", "joints", "tau_max", "home",
                                                          "friction", "links", "load", "name"}},
    )
    if np.any(desc.tau_max <= 0):
        raise DescriptionError(f"{src}: tau_max must be positive")
    return desc.with_load(load or desc.load)


def tau_max_problem(tau_max, desc: RobotDescription) -> str | None:
    """Why a torque limit ``tau_max`` (one per joint) is not acceptable for ``desc``'s
    motors, or None: an entry above its motor limit would never clip (the saturation must
    protect the motors). The nodes raise it as a parameter error of ``tau_max``."""
    for j, (v, lim) in enumerate(zip(tau_max, desc.tau_max), start=1):
        if v > lim:
            return (f"of joint {j} ({desc.joints[j - 1]}) must not exceed its motor limit "
                    f"{float(lim):g} N·m (robot description {desc.source}), got {v!r}")
    return None


def urdf(desc: RobotDescription, load: str | None = None) -> str:
    """URDF of the arm for a load case. Joint i sits at DH frame i-1 and turns about its z;
    the fixed DH offset Tz(d) Tx(a) Rx(alpha) of link i is the origin of joint i+1 (and of
    the ``tip`` frame after link 3)."""
    load = load or desc.load

    def f(v) -> str:  # shortest exact text of a float
        return repr(float(v))

    out = ['<?xml version="1.0"?>', f'<robot name="rrr_robot_{load}">', '  <link name="base_link"/>']
    parent = "base_link"
    origin = (0.0, 0.0, 0.0)  # x, z, roll of the joint origin in the parent frame
    for i in range(3):
        m, c, inertia = desc.link_inertial(i, load)
        link = f"link{i + 1}"
        x, z, roll = origin
        out.append(f'  <joint name="{desc.joints[i]}" type="revolute">')
        out.append(f'    <parent link="{parent}"/><child link="{link}"/>')
        out.append(f'    <origin xyz="{f(x)} 0 {f(z)}" rpy="{f(roll)} 0 0"/>')
        out.append(f'    <axis xyz="0 0 1"/><limit effort="{f(desc.tau_max[i])}" velocity="100" '
                   'lower="-1000" upper="1000"/>')  # unlimited range; revolute keeps nq = 3
        out.append("  </joint>")
        out.append(f'  <link name="{link}">')
        if m > 0:
            ix = inertia
            out.append(f'    <inertial><origin xyz="{f(c[0])} {f(c[1])} {f(c[2])}" rpy="0 0 0"/>'
                       f'<mass value="{f(m)}"/>')
            out.append(f'      <inertia ixx="{f(ix[0, 0])}" ixy="{f(ix[0, 1])}" ixz="{f(ix[0, 2])}" '
                       f'iyy="{f(ix[1, 1])}" iyz="{f(ix[1, 2])}" izz="{f(ix[2, 2])}"/></inertial>')
        # a simple visual: a cylinder along the link's a-offset, for RViz
        length = max(float(desc.a[i]), 0.05)
        out.append(f'    <visual><origin xyz="{f(desc.a[i] / 2)} 0 {f(desc.d[i])}" '
                   f'rpy="0 {f(math.pi / 2)} 0"/><geometry><cylinder radius="0.02" '
                   f'length="{f(length)}"/></geometry></visual>')
        out.append("  </link>")
        parent = link
        origin = (float(desc.a[i]), float(desc.d[i]), float(desc.alpha[i]))
    x, z, roll = origin
    out.append('  <joint name="tip_joint" type="fixed">')
    out.append(f'    <parent link="{parent}"/><child link="tip"/>')
    out.append(f'    <origin xyz="{f(x)} 0 {f(z)}" rpy="{f(roll)} 0 0"/>')
    out.append("  </joint>")
    out.append('  <link name="tip"/>')
    out.append("</robot>")
    return "\n".join(out) + "\n"
