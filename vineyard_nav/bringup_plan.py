"""The node graph a bring-up starts, worked out once for `vineyard-nav bringup` and for
launch/navigation.launch.py, so both take the same arguments with the same meaning:

  robot         jackal, husky or sim: config/<robot>.yaml, the base of every node's parameters
  namespace     the robot namespace; empty takes `system: namespace` from
                /etc/clearpath/robot.yaml when that file exists, "/" forces none
  params_files  parameters YAML files layered over the robot config, later ones win
  use_sim_time  set on every node
  log_level     debug, info, warn, error or fatal
  autostart     the supervisor starts the mission at once; unset keeps the config's value
  use_respawn   restart a node that dies; off, so a crashed controller never comes back and
                drives again with no operator watching

Pure Python (PyYAML for robot.yaml, no ROS): the CLI runs it without the launch package and
the launch file imports it from the installed vineyard_nav.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from vineyard_nav.paths import dds_profile_environment, share_directory

ROBOTS = ("jackal", "husky", "sim")
LOG_LEVELS = ("debug", "info", "warn", "error", "fatal")
NAVIGATION_NODES = (
    "row_detector", "nmpc_controller", "fallback_controller", "target_detector",
    "target_approach", "supervisor",
)
MODULES = {
    "row_detector": "vineyard_nav.nodes.row_detector",
    "nmpc_controller": "vineyard_nav.nodes.nmpc_controller",
    "fallback_controller": "vineyard_nav.nodes.fallback_controller",
    "target_detector": "vineyard_nav.nodes.target_detector",
    "target_approach": "vineyard_nav.nodes.target_approach",
    "supervisor": "vineyard_nav.nodes.supervisor",
    "baseline_controller": "vineyard_nav.nodes.baseline_controller",
    "simulator": "vineyard_nav.sim.node",
}
# Nodes outside the loop that steers: the detector decodes every 2 MB cloud too, and yields
# to the row detector and the NMPC when they compete for the cores, trading its own latency
# for theirs (`vineyard-nav eval --scenarios target_box`, column cloud-to-cmd p95).
NICENESS = {"target_detector": 5}
CLEARPATH_ROBOT_YAML = Path("/etc/clearpath/robot.yaml")
NO_NAMESPACE = "/"
# The exit code of a node that refused its start-up parameters: it would only fail again, so
# a bring-up never restarts it and stops the whole graph instead of leaving half of it up.
PARAMETER_ERROR_EXIT_CODE = 2


def parse_flag(text: str | bool) -> bool:
    """true/false as a launch argument or a CLI value spells it."""
    if isinstance(text, bool):
        return text
    value = text.strip().lower()
    if value in ("true", "1", "yes", "on"):
        return True
    if value in ("false", "0", "no", "off"):
        return False
    raise ValueError(f"expected true or false, got '{text}'")


def split_files(text: str) -> tuple[Path, ...]:
    """Parameters files from one launch argument: comma-separated, empty for none."""
    return tuple(Path(part.strip()) for part in text.split(",") if part.strip())


def clearpath_namespace(robot_yaml: Path = CLEARPATH_ROBOT_YAML) -> str:
    """`system: namespace` of a Clearpath robot.yaml; empty when the file or key is absent.

    Raises ValueError when the file exists but is not YAML: guessing no namespace would put
    the nodes beside, not on, the robot's topics."""
    if not robot_yaml.is_file():
        return ""
    try:
        with robot_yaml.open() as stream:
            content = yaml.safe_load(stream) or {}
    except (OSError, yaml.YAMLError) as error:
        raise ValueError(f"cannot read the namespace from {robot_yaml}: {error}") from error
    system = content.get("system") if isinstance(content, dict) else None
    namespace = system.get("namespace") if isinstance(system, dict) else None
    return str(namespace).strip("/") if namespace else ""


def resolve_namespace(requested: str, robot_yaml: Path = CLEARPATH_ROBOT_YAML) -> str:
    """The namespace without slashes: as requested, else robot.yaml's, "/" for none."""
    if requested.strip() == NO_NAMESPACE:
        return ""
    return requested.strip().strip("/") or clearpath_namespace(robot_yaml)


@dataclass(frozen=True)
class BringupArguments:
    robot: str = "jackal"
    namespace: str = ""
    params_files: tuple[Path, ...] = ()
    use_sim_time: bool = False
    log_level: str = "info"
    autostart: bool | None = None
    use_respawn: bool = False
    nodes: tuple[str, ...] = NAVIGATION_NODES

    def __post_init__(self) -> None:
        if self.robot not in ROBOTS:
            raise ValueError(f"robot must be one of {', '.join(ROBOTS)}, got '{self.robot}'")
        if self.log_level not in LOG_LEVELS:
            raise ValueError(
                f"log_level must be one of {', '.join(LOG_LEVELS)}, got '{self.log_level}'")
        unknown = [name for name in self.nodes if name not in MODULES]
        if unknown:
            raise ValueError(f"unknown nodes: {', '.join(unknown)}")


@dataclass(frozen=True)
class NodeLaunch:
    """One node process: what `ros2 launch` and `vineyard-nav bringup` both start."""

    name: str
    namespace: str = ""
    params_files: tuple[Path, ...] = ()
    parameters: tuple[tuple[str, bool | int | float | str], ...] = ()
    log_level: str = ""
    niceness: int = 0
    respawn: bool = False
    extra_arguments: tuple[str, ...] = ()

    @property
    def executable(self) -> str:
        """The console script in lib/vineyard_nav, the name `ros2 run` takes."""
        return self.name

    @property
    def module(self) -> str:
        return MODULES[self.name]

    @property
    def prefix(self) -> str | None:
        """What launch_ros puts before the executable (only ever lowers priority)."""
        return f"nice -n {self.niceness}" if self.niceness > 0 else None

    def ros_arguments(self, with_namespace: bool = True) -> list[str]:
        """The arguments after --ros-args; launch_ros sets the namespace itself."""
        arguments: list[str] = []
        for params_file in self.params_files:
            arguments += ["--params-file", str(params_file)]
        for name, value in self.parameters:
            arguments += ["-p", f"{name}:={_yaml_value(value)}"]
        if self.log_level:
            arguments += ["--log-level", self.log_level]
        if with_namespace and self.namespace:
            arguments += ["-r", f"__ns:=/{self.namespace}"]
        if self.namespace:
            # Clearpath publishes tf inside the robot's namespace; tf2's listener subscribes
            # to the absolute /tf and /tf_static unless remapped (as Clearpath's launch does).
            arguments += ["-r", "/tf:=tf", "-r", "/tf_static:=tf_static"]
        return [*arguments, *self.extra_arguments]


def _yaml_value(value: bool | int | float | str) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)


@dataclass(frozen=True)
class BringupPlan:
    namespace: str
    nodes: tuple[NodeLaunch, ...]
    # Added to every node's environment: our Fast DDS profile, unless one is chosen already.
    environment: Mapping[str, str] = field(default_factory=dict)


def plan(arguments: BringupArguments, share: Path | None = None,
         environment: Mapping[str, str] | None = None,
         robot_yaml: Path = CLEARPATH_ROBOT_YAML) -> BringupPlan:
    """Every node of the bring-up with its parameters files, overrides, niceness and
    respawn. Raises FileNotFoundError for a missing robot config or parameters file."""
    if share is None:
        share = share_directory()
    robot_config = share / "config" / f"{arguments.robot}.yaml"
    params_files = (robot_config, *arguments.params_files)
    for params_file in params_files:
        if not params_file.is_file():
            raise FileNotFoundError(f"no parameters file {params_file}")
    namespace = resolve_namespace(arguments.namespace, robot_yaml)
    nodes = tuple(
        NodeLaunch(name=name, namespace=namespace, params_files=params_files,
                   parameters=node_parameters(name, arguments),
                   log_level=arguments.log_level, niceness=NICENESS.get(name, 0),
                   respawn=arguments.use_respawn)
        for name in arguments.nodes)
    return BringupPlan(namespace=namespace, nodes=nodes, environment=dds_profile_environment(
        share, os.environ if environment is None else environment))


def node_parameters(name: str, arguments: BringupArguments
                    ) -> tuple[tuple[str, bool | int | float | str], ...]:
    """The overrides the arguments give one node, applied over every parameters file."""
    parameters: list[tuple[str, bool | int | float | str]] = [
        ("use_sim_time", arguments.use_sim_time)]
    if name == "supervisor" and arguments.autostart is not None:
        parameters.append(("autostart", arguments.autostart))
    return tuple(parameters)


def node_launches(names: Sequence[str], params_files: Sequence[Path], namespace: str = "",
                  niceness: Mapping[str, int] | None = None, respawn: bool = False,
                  extra_arguments: Mapping[str, Sequence[str]] | None = None
                  ) -> tuple[NodeLaunch, ...]:
    """Node processes from explicit files, for harnesses (demo, evaluation) that write
    their own parameters rather than start from a robot config."""
    niceness = NICENESS if niceness is None else niceness
    extra_arguments = extra_arguments or {}
    return tuple(
        NodeLaunch(name=name, namespace=namespace.strip("/"), params_files=tuple(params_files),
                   niceness=niceness.get(name, 0), respawn=respawn,
                   extra_arguments=tuple(extra_arguments.get(name, ())))
        for name in names)
