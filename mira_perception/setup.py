from setuptools import find_packages, setup

PACKAGE = "mira_perception"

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
    description="Capture of posed wrist-camera images and the NeRF scene representation.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "calibrate_camera = mira_perception.calibrate_camera:main",
            "capture_node = mira_perception.capture_node:main",
            "nerf_node = mira_perception.nerf_node:main",
        ],
    },
)
