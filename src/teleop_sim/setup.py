"""ament_python package teleop_sim."""

from setuptools import find_packages, setup

PACKAGE_NAME = "teleop_sim"

setup(
    name=PACKAGE_NAME,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={PACKAGE_NAME: ["py.typed"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE_NAME]),
        ("share/" + PACKAGE_NAME, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="teleop developers",
    maintainer_email="teleop@example.org",
    description=(
        "Simulated 1-DOF linear motor with operator and environment models, and the sim "
        "device node."
    ),
    license="Apache-2.0",
    entry_points={
        "console_scripts": ["teleop_sim_node = teleop_sim.__main__:main"],
        "teleop.components": ["teleop_sim_node = teleop_sim.node:component"],
    },
)
