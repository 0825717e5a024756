from glob import glob

from setuptools import find_packages, setup

PACKAGE = "rpa_camera"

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
    description="The camera side: image codec, camera model and camera_info, camera_node, calibration.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "calibrate_camera = rpa_camera.calibration.cli:main",
            "camera_node = rpa_camera.camera_node:main",
        ],
    },
)
