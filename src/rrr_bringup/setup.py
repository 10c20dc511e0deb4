"""ament_python package rrr_bringup; also pip-installable (pip install -e src/rrr_bringup)."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = "rrr_bringup"

# Console scripts: each is a node/tool, found by `ros2 run rrr_bringup <name>` on a ROS install.
CONSOLE_SCRIPTS = [
    "rrr-demo = rrr_bringup.demo:main",
    "rrr-offline = rrr_bringup.offline:main",
    "rrr-bringup = rrr_bringup.bringup:main",
    "rrr-trial = rrr_bringup.trial_cli:main",
    "rrr-replay = rrr_bringup.replay:main",
    "rrr-bag-recover = rrr_bringup.bag_recover:main",
    "rrr-hinf-design = rrr_bringup.hinf_design:main",
]

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "tests"]),
    package_data={PACKAGE: ["config/*.yaml", "config/*.xml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
        ("share/" + PACKAGE + "/config", glob(PACKAGE + "/config/*.yaml")
         + glob(PACKAGE + "/config/*.xml")),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="RRR stack maintainers",
    description=open("package.xml").read().split("<description>")[1].split("</description>")[0],
    license="Apache-2.0",
    entry_points={"console_scripts": CONSOLE_SCRIPTS},
)
