from glob import glob

from setuptools import find_packages, setup

PACKAGE = "rpa_cnn"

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
    description="CNN classifier (PyTorch): model, training, parameter study and a classification service.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "cnn_node = rpa_cnn.cnn_node:main",
            "sweep = rpa_cnn.sweep:main",
            "n50 = rpa_cnn.n50_cli:main",
            "train = rpa_cnn.cli:main",
        ],
    },
)
