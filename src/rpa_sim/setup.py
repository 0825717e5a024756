from setuptools import find_packages, setup

PACKAGE = "rpa_sim"
SOURCES = "rpa_camera__camera_sources"  # camera_node's source registry (rpa_camera.camera_sources.registry)

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/ament_index/resource_index/{SOURCES}", [f"resource/{SOURCES}/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="rpa-vision maintainers",
    maintainer_email="maintainers@rpa-vision.org",
    description="Stand-ins for the world: the renderer, the simulated camera, the autopilot stand-in, sim_flight.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "sim_flight = rpa_sim.sim_flight:main",
            "sim_autopilot = rpa_sim.autopilot.sim_autopilot:main",
        ],
    },
)
