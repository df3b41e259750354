"""ament_python package teleop_bringup."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE_NAME = "teleop_bringup"

setup(
    name=PACKAGE_NAME,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={PACKAGE_NAME: ["py.typed"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE_NAME]),
        ("share/" + PACKAGE_NAME, ["package.xml"]),
        ("share/" + PACKAGE_NAME + "/config", glob("config/*.yaml")),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="teleop developers",
    maintainer_email="teleop@example.org",
    description=(
        "Bring-up: the teleop CLI, offline closed-loop runner and scenarios, launch-free "
        "graph harness, parameter files, bag record/replay."
    ),
    license="Apache-2.0",
    entry_points={"console_scripts": ["teleop = teleop_bringup.cli:main"]},
)
