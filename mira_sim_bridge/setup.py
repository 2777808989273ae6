from setuptools import find_packages, setup

PACKAGE = "mira_sim_bridge"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="MIRA cell team",
    maintainer_email="mira-cell@example.com",
    description="pybullet UR5 kitting cell that presents the UR driver and wrist camera interfaces.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "sim_bridge = mira_sim_bridge.bridge_node:main",
        ],
    },
)
