from glob import glob

from setuptools import find_packages, setup

PACKAGE = "mira_bringup"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", sorted(glob("config/*.yaml"))),
        (f"share/{PACKAGE}/launch", sorted(glob("launch/*.launch.py"))),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="MIRA cell team",
    maintainer_email="mira-cell@example.com",
    description="Parameters, launch files and a process launcher for the MIRA cell.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "stack = mira_bringup.stack:main",
            "demo = mira_bringup.demo:main",
        ],
    },
)
