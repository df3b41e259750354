"""ament_python package teleop_estimator."""

from setuptools import find_packages, setup

PACKAGE_NAME = "teleop_estimator"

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
        "Online environment estimation (contact models x RLS variants, contact detection) "
        "at the slave site."
    ),
    license="Apache-2.0",
    entry_points={
        "console_scripts": ["teleop_estimator_node = teleop_estimator.__main__:main"],
        "teleop.components": ["teleop_estimator_node = teleop_estimator.node:component"],
    },
)
