"""ament_python package teleop_hardware."""

from setuptools import find_packages, setup

PACKAGE_NAME = "teleop_hardware"

setup(
    name=PACKAGE_NAME,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={PACKAGE_NAME: ["py.typed", "data/*.eds"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE_NAME]),
        ("share/" + PACKAGE_NAME, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="teleop developers",
    maintainer_email="teleop@example.org",
    description=(
        "CiA 402 drives over CANopen (cyclic synchronous torque) as a lifecycle device node, "
        "and an emulated drive."
    ),
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "teleop_hardware_node = teleop_hardware.__main__:main",
            "teleop_emulated_drive = teleop_hardware.emulated_drive:main",
        ],
        "teleop.components": ["teleop_hardware_node = teleop_hardware.node:component"],
        "can.interface": ["udp_loopback = teleop_hardware.loopback_bus:LoopbackUdpBus"],
    },
)
