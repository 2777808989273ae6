from setuptools import find_packages, setup

PACKAGE = "mira_console"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={PACKAGE: ["static/*"]},
    include_package_data=True,
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="MIRA cell team",
    maintainer_email="mira-cell@example.com",
    description="The operator console: a web page to run and watch the cell.",
    license="Apache-2.0",
    entry_points={"console_scripts": ["console_node = mira_console.console_node:main"]},
)
