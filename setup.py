"""ament_python package: installs with colcon on a rover and with pip in a plain venv."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "vineyard_nav"

NODES = {
    "row_detector": "vineyard_nav.nodes.row_detector:main",
    "nmpc_controller": "vineyard_nav.nodes.nmpc_controller:main",
    "fallback_controller": "vineyard_nav.nodes.fallback_controller:main",
    "target_detector": "vineyard_nav.nodes.target_detector:main",
    "target_approach": "vineyard_nav.nodes.target_approach:main",
    "supervisor": "vineyard_nav.nodes.supervisor:main",
    "baseline_controller": "vineyard_nav.nodes.baseline_controller:main",
    "simulator": "vineyard_nav.sim.node:main",
}

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml") + glob("config/*.xml")),
        (f"share/{PACKAGE}/config/scenarios", glob("config/scenarios/*.yaml")),
        (f"share/{PACKAGE}/launch", glob("launch/*.launch.py")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="vineyard_nav developers",
    maintainer_email="vineyard-nav@example.org",
    description="GPS-free NMPC row navigation in vineyards from one RGB-D camera.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "vineyard-nav = vineyard_nav.cli:main",
            *(f"{name} = {target}" for name, target in NODES.items()),
        ],
    },
)
