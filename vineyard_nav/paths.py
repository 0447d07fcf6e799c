"""Where our config files are: the source tree, or the ament share directory on a rover."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

__all__ = ["FASTDDS_PROFILE", "FASTDDS_PROFILE_VARIABLE", "config_file", "dds_environment",
           "dds_profile_environment", "scenario_file", "share_directory"]

_SOURCE_ROOT = Path(__file__).resolve().parent.parent
FASTDDS_PROFILE_VARIABLE = "FASTRTPS_DEFAULT_PROFILES_FILE"
FASTDDS_PROFILE = "fastdds_large_clouds.xml"


def share_directory() -> Path:
    """The folder holding config/ (and launch/): source checkout first, then ament."""
    if (_SOURCE_ROOT / "config").is_dir():
        return _SOURCE_ROOT
    try:
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory("vineyard_nav"))
    except (ImportError, LookupError, ValueError) as error:
        raise FileNotFoundError("cannot find the vineyard_nav config directory") from error


def config_file(name: str) -> Path:
    """config/<name>.yaml (a robot: jackal, husky, sim)."""
    path = share_directory() / "config" / f"{name}.yaml"
    if not path.is_file():
        raise FileNotFoundError(f"no config file {path}")
    return path


def dds_profile_environment(share: Path, environment: Mapping[str, str]) -> dict[str, str]:
    """Shared memory large enough for camera clouds, unless a profile was chosen already."""
    profile = share / "config" / FASTDDS_PROFILE
    if environment.get(FASTDDS_PROFILE_VARIABLE) or not profile.is_file():
        return {}
    return {FASTDDS_PROFILE_VARIABLE: str(profile)}


def dds_environment(environment: dict[str, str] | None = None) -> dict[str, str]:
    """The environment with our Fast DDS profile (shared memory for large clouds), unless
    the user already chose a profile file; returns a copy."""
    environment = dict(os.environ if environment is None else environment)
    return {**environment, **dds_profile_environment(share_directory(), environment)}


def scenario_file(name: str) -> Path:
    """A scenario by name (config/scenarios/<name>.yaml) or by path."""
    candidate = Path(name)
    if candidate.suffix in (".yaml", ".yml") and candidate.is_file():
        return candidate
    path = share_directory() / "config" / "scenarios" / f"{name}.yaml"
    if not path.is_file():
        available = sorted(p.stem for p in (path.parent).glob("*.yaml"))
        raise FileNotFoundError(f"no scenario '{name}' (available: {', '.join(available)})")
    return path
