"""ament_python package rrr_trajectory; also pip-installable (pip install -e src/rrr_trajectory)."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = "rrr_trajectory"

# Console scripts: each is a node/tool, found by `ros2 run rrr_trajectory <name>` on a ROS install.
CONSOLE_SCRIPTS = [
    "trajectory_node = rrr_trajectory.trajectory_node:main",
    "rrr-exciting-design = rrr_trajectory.exciting_design:main",
]

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "tests"]),
    package_data={PACKAGE: ["config/*.yaml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
        ("share/" + PACKAGE + "/config", glob(PACKAGE + "/config/*.yaml")),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="RRR stack maintainers",
    description=open("package.xml").read().split("<description>")[1].split("</description>")[0],
    license="Apache-2.0",
    entry_points={"console_scripts": CONSOLE_SCRIPTS},
)
