"""The package installed the way a rover's `colcon build` installs it: the ament index
entry, package.xml, configs and launch file in share/, and every node executable plus the
`vineyard-nav` CLI in lib/vineyard_nav, where `ros2 run vineyard_nav <name>` looks.

colcon comes from PyPI (colcon-common-extensions) into a virtual environment kept under the
temporary directory between runs; the test is skipped only when it cannot be installed.
"""

from __future__ import annotations

import importlib.util
import os
import shutil
import subprocess
import sys
import tempfile
import venv
from pathlib import Path

import pytest

from conftest import REPOSITORY

COLCON_VENV = Path(tempfile.gettempdir()) / "vineyard_nav-colcon-venv"
EXECUTABLES = ("row_detector", "nmpc_controller", "fallback_controller", "target_detector",
               "target_approach", "supervisor", "simulator", "vineyard-nav")


def _colcon() -> Path:
    """colcon in its own virtual environment (never the project's), made once."""
    colcon = COLCON_VENV / "bin" / "colcon"
    if colcon.exists():
        return colcon
    shutil.rmtree(COLCON_VENV, ignore_errors=True)
    venv.EnvBuilder(with_pip=True).create(COLCON_VENV)
    result = subprocess.run(
        [str(COLCON_VENV / "bin" / "python"), "-m", "pip", "install", "-q",
         "colcon-common-extensions", "setuptools"],
        capture_output=True, text=True, timeout=300)
    if result.returncode != 0 or not colcon.exists():
        shutil.rmtree(COLCON_VENV, ignore_errors=True)
        pytest.skip("colcon-common-extensions could not be installed from the package "
                    f"index: {result.stderr.strip()[-300:]}")
    return colcon


def _source_tree(destination: Path) -> None:
    """The files git tracks (as a clone has them), without outputs or bags."""
    tracked = subprocess.run(["git", "ls-files", "-z"], cwd=REPOSITORY, capture_output=True,
                             check=True).stdout.decode().split("\0")
    for name in filter(None, tracked):
        source = REPOSITORY / name
        if name.startswith(("bags/", "test/")) or not source.is_file():
            continue
        target = destination / name
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(source, target)


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> Path:
    colcon = _colcon()
    workspace = tmp_path_factory.mktemp("workspace")
    _source_tree(workspace / "src" / "vineyard_nav")
    environment = {key: value for key, value in os.environ.items()
                   if key not in ("PYTHONPATH", "AMENT_PREFIX_PATH", "COLCON_PREFIX_PATH")}
    result = subprocess.run([str(colcon), "build", "--base-paths", "src"], cwd=workspace,
                            env=environment, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    return workspace / "install" / "vineyard_nav"


def test_colcon_installs_the_ament_layout(installed):
    share = installed / "share"
    assert (share / "ament_index" / "resource_index" / "packages" / "vineyard_nav").is_file()
    assert (share / "vineyard_nav" / "package.xml").is_file()
    shipped = {path.name for path in (REPOSITORY / "config").glob("*.yaml")}
    assert shipped and shipped <= {
        path.name for path in (share / "vineyard_nav" / "config").glob("*.yaml")}
    assert (share / "vineyard_nav" / "config" / "fastdds_large_clouds.xml").is_file()
    assert (share / "vineyard_nav" / "launch" / "navigation.launch.py").is_file()
    for name in EXECUTABLES:
        executable = installed / "lib" / "vineyard_nav" / name
        assert executable.is_file() and os.access(executable, os.X_OK), name


def test_the_installed_package_plans_its_bringup_from_the_ament_share(installed):
    """Outside the source tree the configs come from the ament index, as on a rover."""
    (site_packages,) = (installed / "lib").glob("python3*/site-packages")
    script = (
        "from vineyard_nav import bringup_plan, paths\n"
        "assert 'site-packages' in bringup_plan.__file__, bringup_plan.__file__\n"
        "plan = bringup_plan.plan(bringup_plan.BringupArguments(robot='husky'))\n"
        "print(plan.nodes[0].params_files[0])\n")
    environment = {**os.environ, "PYTHONPATH": str(site_packages),
                   "AMENT_PREFIX_PATH": str(installed)}
    # Run from the install tree: `python -c` puts the working directory first on sys.path.
    result = subprocess.run([sys.executable, "-c", script], env=environment, cwd=installed,
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert Path(result.stdout.strip()) == (
        installed / "share" / "vineyard_nav" / "config" / "husky.yaml")


def test_nothing_on_the_node_path_imports_open3d():
    """A rover needs no Open3D: only the simulator and the paper's literal baseline use it."""
    script = (
        "import sys\n"
        "import vineyard_nav.cli, vineyard_nav.bringup_plan, vineyard_nav.tools.bringup\n"
        "for name in ('row_detector', 'nmpc_controller', 'fallback_controller',\n"
        "             'target_detector', 'target_approach', 'supervisor'):\n"
        "    __import__('vineyard_nav.nodes.' + name)\n"
        "assert 'open3d' not in sys.modules\n")
    if importlib.util.find_spec("rclpy") is None:
        pytest.skip("rclpy is not installed")
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                            timeout=120, cwd=REPOSITORY,
                            env={**os.environ, "PYTHONPATH": str(REPOSITORY)})
    assert result.returncode == 0, result.stderr
