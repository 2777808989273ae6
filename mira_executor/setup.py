from setuptools import find_packages, setup

PACKAGE = "mira_executor"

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
    description="Suction pick-and-place primitive, the /mira/kit action and kit_once.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "oracle_episode = mira_executor.oracle_episode:main",
            "executor_node = mira_executor.executor_node:main",
            "kit_once = mira_executor.kit_once:main",
            "ur_io_adapter = mira_executor.ur_io_adapter:main",
        ],
    },
)
