"""ament_python package teleop_channel."""

from setuptools import find_packages, setup

PACKAGE_NAME = "teleop_channel"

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
        "Emulated network: per-direction delay, jitter, trace, loss, reorder and "
        "duplication for serialized messages."
    ),
    license="Apache-2.0",
    entry_points={
        "console_scripts": ["teleop_channel_node = teleop_channel.__main__:main"],
        "teleop.components": ["teleop_channel_node = teleop_channel.node:component"],
    },
)
