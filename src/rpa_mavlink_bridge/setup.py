from glob import glob

from setuptools import find_packages, setup

PACKAGE = "rpa_mavlink_bridge"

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
    description="MAVLink bridge: forwards VPS poses to ArduCopter as VISION_POSITION_ESTIMATE.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "bridge_node = rpa_mavlink_bridge.bridge_node:main",
            "sim_autopilot = rpa_mavlink_bridge.moved:sim_autopilot",  # moved to rpa_sim: an alias
            "mavlink_keygen = rpa_mavlink_bridge.keygen:main",
        ],
    },
)
