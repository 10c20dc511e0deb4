"""Where a package's installed files are: the one lookup of config files (ROS-free).

Every RRR package keeps its configuration in ``<pkg>/config/`` inside its Python package
(``src/<pkg>/<pkg>/config/``): the core configs (robot.yaml, plant.yaml, trajectory.yaml,
hinf.yaml) and the ROS parameter files of its nodes (``<node>.yaml``). setup.py installs
them twice, as package data and to ``share/<pkg>/config`` (the ROS convention), so

- on a ROS install (colcon, ``AMENT_PREFIX_PATH`` set and the package in its ament index)
  :func:`package_share` is ``get_package_share_directory(pkg)``, as for ``ros2 run`` /
  ``ros2 launch`` users: ``$(ros2 pkg prefix rrr_sim)/share/rrr_sim/config/plant_node.yaml``;
- otherwise (the editable pip install of scripts/bootstrap, or a plain pip install) it is
  the package's own directory, i.e. the source tree ``src/<pkg>/<pkg>/`` when editable.

Neither depends on the working directory. ``package://<pkg>/<path>`` (the ROS resource
URL form, as in URDF meshes) names a file relative to :func:`package_share`, e.g.
``package://rrr_sim/config/plant_node.yaml`` in rrr_bringup's bringup.yaml.
"""
from __future__ import annotations

import os
import importlib.util
from pathlib import Path

URL_PREFIX = "package://"


class PackageFileError(FileNotFoundError):
    """A package's file is not where the lookup looked; the message names both."""


def _ament_share(package: str) -> Path | None:
    """share/<package> from the ament index, or None (no ROS install or not registered)."""
    if not os.environ.get("AMENT_PREFIX_PATH"):
        return None
    try:
        from ament_index_python.packages import (PackageNotFoundError,
                                                 get_package_share_directory)
    except ImportError:
        return None
    try:
        return Path(get_package_share_directory(package))
    except (PackageNotFoundError, LookupError, OSError, ValueError):
        return None


def _package_dir(package: str) -> Path | None:
    """The directory of the importable Python package ``package`` (None if not importable),
    found without importing it (rrr_trajectory's import takes scipy: a second)."""
    try:
        spec = importlib.util.find_spec(package)
    except (ImportError, ValueError):
        return None
    if spec is None or not spec.submodule_search_locations:
        return None
    return Path(next(iter(spec.submodule_search_locations)))


def package_share(package: str) -> Path:
    """The directory holding ``config/`` of ``package``: share/<package> of a ROS install
    (if its ament index has the package and the share has config/), else the Python
    package's directory (the source tree in an editable install)."""
    share = _ament_share(package)
    if share is not None and (share / "config").is_dir():
        return share
    here = _package_dir(package)
    if here is not None:
        return here
    raise PackageFileError(f"package {package!r} is neither in the ament index "
                           f"(AMENT_PREFIX_PATH={os.environ.get('AMENT_PREFIX_PATH', '')!r}) "
                           "nor an importable Python package")


def config_dir(package: str) -> Path:
    """``<package_share(package)>/config``."""
    return package_share(package) / "config"


def config_path(package: str, name: str, must_exist: bool = True) -> Path:
    """The config file ``name`` of ``package`` (e.g. ``config_path("rrr_sim",
    "plant_node.yaml")``); ``must_exist``: raise PackageFileError naming where it looked."""
    path = config_dir(package) / name
    if must_exist and not path.is_file():
        raise PackageFileError(f"config file {name!r} of package {package} not found: "
                               f"{path} does not exist")
    return path


def resolve(ref: str | os.PathLike, base: Path | None = None) -> Path:
    """A file reference: ``package://<pkg>/<path>`` (relative to :func:`package_share`),
    an absolute path, or a path relative to ``base`` (default: the working directory).
    The result is absolute; existence is not checked."""
    text = os.fspath(ref)
    if text.startswith(URL_PREFIX):
        package, _, rel = text[len(URL_PREFIX):].partition("/")
        if not package or not rel:
            raise PackageFileError(f"{text!r}: expected package://<package>/<path>")
        return package_share(package) / rel
    path = Path(text).expanduser()
    return path if path.is_absolute() else (base or Path.cwd()) / path
