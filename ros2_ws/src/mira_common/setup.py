from setuptools import find_packages, setup

PACKAGE = "mira_common"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={PACKAGE: ["fastdds_profiles.xml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="MIRA cell team",
    maintainer_email="mira-cell@example.com",
    description="Shared pure-Python pieces of the MIRA cell: UR5 model and IK, frames, camera and capture-set types, message conversion.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [],
    },
)
