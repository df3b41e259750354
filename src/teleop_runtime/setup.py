"""ament_python package teleop_runtime."""

from setuptools import find_packages, setup

PACKAGE_NAME = "teleop_runtime"

setup(
    name=PACKAGE_NAME,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={PACKAGE_NAME: ["py.typed"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE_NAME]),
        ("share/" + PACKAGE_NAME, ["package.xml"]),
    ],
    install_requires=["setuptools", "numpy"],
    zip_safe=False,
    maintainer="teleop developers",
    maintainer_email="teleop@example.org",
    description=(
        "The rclpy layer of teleop: process session (start, spin, stop, teardown), "
        "parameter declarations, diagnostics, QoS of the topic contract."
    ),
    license="Apache-2.0",
    entry_points={"console_scripts": ["teleop_container = teleop_runtime.__main__:main"]},
)
