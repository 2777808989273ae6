from setuptools import find_packages, setup

PACKAGE = "mira_policy"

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
    description="Pick and pick-conditioned place over rendered views (MIRA policy).",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "collect_demos = mira_policy.collect:main",
            "train = mira_policy.train_cli:main",
            "make_model = mira_policy.make_model:main",
            "assemble = mira_policy.assemble:main",
            "rerender_demos = mira_policy.rerender:main",
            "policy_node = mira_policy.policy_node:main",
            "teach_node = mira_policy.teach_node:main",
            "teach = mira_policy.teach:main",
        ],
    },
)
