"""ament_python package rrr_ilc; also pip-installable (pip install -e src/rrr_ilc)."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = "rrr_ilc"

# Console scripts: each is a node/tool, found by `ros2 run rrr_ilc <name>` on a ROS install.
CONSOLE_SCRIPTS = [
    "ilc_node = rrr_ilc.ilc_node:main",
    "rrr-main = rrr_ilc.cli.main_job:main",
    "rrr-learn = rrr_ilc.cli.learn:main",
    "rrr-identify = rrr_ilc.cli.identify:main",
    "rrr-frf = rrr_ilc.cli.frf:main",
    "rrr-ilc-design = rrr_ilc.cli.ilc_design:main",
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
