"""ament_python package rrr_control; also pip-installable (pip install -e src/rrr_control)."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = "rrr_control"

# Console scripts: each is a node/tool, found by `ros2 run rrr_control <name>` on a ROS install.
CONSOLE_SCRIPTS = [
    "homing_node = rrr_control.homing_node:main",
    "controller_node = rrr_control.controller_node:main",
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
