from glob import glob

from setuptools import find_packages, setup

PACKAGE = "rpa_vps"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*")),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="rpa-vision maintainers",
    maintainer_email="maintainers@rpa-vision.org",
    description="Vision-based positioning: chessboard detector, pose solver, tracking and vps_node.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "vps_node = rpa_vps.vps_node:main",
        ],
    },
)
