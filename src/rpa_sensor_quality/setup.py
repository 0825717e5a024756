from glob import glob

from setuptools import find_packages, setup

PACKAGE = "rpa_sensor_quality"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    package_data={PACKAGE: ["data/*.yaml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*")),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="rpa-vision maintainers",
    maintainer_email="maintainers@rpa-vision.org",
    description="Sensor-quality services.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "sensor_quality_node = rpa_sensor_quality.node:main",
            "sensor_quality = rpa_sensor_quality.cli:main",
        ],
    },
)
