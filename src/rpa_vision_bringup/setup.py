from glob import glob

from setuptools import find_packages, setup

PACKAGE = "rpa_vision_bringup"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*")),
        (f"share/{PACKAGE}/launch", glob("launch/*.launch.py")),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="rpa-vision maintainers",
    maintainer_email="maintainers@rpa-vision.org",
    description="Bring-up of the rpa-vision suite.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "sim_flight = rpa_vision_bringup.moved:sim_flight",  # moved to rpa_sim: an alias
            "flight_monitor = rpa_vision_bringup.monitor_node:main",
            "recorder = rpa_vision_bringup.recorder_node:main",
            "analyze_flight = rpa_vision_bringup.analyze_cli:main",
            "bringup = rpa_vision_bringup.bringup_cli:main",
            "dds_profile = rpa_vision_bringup.dds_profile:main",
        ],
    },
)
