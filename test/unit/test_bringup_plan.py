"""One bring-up behaviour: the plan both `vineyard-nav bringup` and the launch file start."""

from __future__ import annotations

import importlib.util
import sys
import types
from pathlib import Path

import pytest

from conftest import REPOSITORY
from vineyard_nav.bringup_plan import (
    NAVIGATION_NODES,
    BringupArguments,
    clearpath_namespace,
    parse_flag,
    plan,
    resolve_namespace,
    split_files,
)
from vineyard_nav.cli import build_parser
from vineyard_nav.paths import FASTDDS_PROFILE_VARIABLE

NO_ROBOT_YAML = Path("/nonexistent/robot.yaml")


def _plan(**arguments):
    return plan(BringupArguments(**arguments), share=REPOSITORY, environment={},
                robot_yaml=NO_ROBOT_YAML)


def _robot_yaml(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "robot.yaml"
    path.write_text(text)
    return path


def test_params_files_are_layered_over_the_robot_config(tmp_path):
    first, second = tmp_path / "a.yaml", tmp_path / "b.yaml"
    for path in (first, second):
        path.write_text("/**:\n  ros__parameters: {}\n")
    bringup = _plan(robot="husky", params_files=(first, second))
    for node in bringup.nodes:
        assert node.params_files == (REPOSITORY / "config" / "husky.yaml", first, second)
        arguments = node.ros_arguments()
        files = [arguments[i + 1] for i, a in enumerate(arguments) if a == "--params-file"]
        assert files == [str(REPOSITORY / "config" / "husky.yaml"), str(first), str(second)]


def test_a_missing_params_file_is_an_error(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"missing\.yaml"):
        _plan(params_files=(tmp_path / "missing.yaml",))


def test_namespace_comes_from_the_clearpath_robot_yaml(tmp_path):
    robot_yaml = _robot_yaml(tmp_path, "serial_number: j100-0000\nsystem:\n"
                                       "  hosts: {}\n  namespace: j100_0000\n")
    assert clearpath_namespace(robot_yaml) == "j100_0000"
    bringup = plan(BringupArguments(robot="jackal"), share=REPOSITORY, environment={},
                   robot_yaml=robot_yaml)
    assert bringup.namespace == "j100_0000"
    tf_remaps = ["-r", "/tf:=tf", "-r", "/tf_static:=tf_static"]
    assert all(node.ros_arguments()[-6:] == ["-r", "__ns:=/j100_0000", *tf_remaps]
               for node in bringup.nodes)
    # launch_ros sets the namespace itself; tf is still remapped into it.
    assert all(node.ros_arguments(with_namespace=False)[-4:] == tf_remaps
               for node in bringup.nodes)


def test_an_explicit_namespace_wins_and_slash_means_none(tmp_path):
    robot_yaml = _robot_yaml(tmp_path, "system:\n  namespace: j100_0000\n")
    assert resolve_namespace("/a200_0000/", robot_yaml) == "a200_0000"
    assert resolve_namespace("/", robot_yaml) == ""
    assert resolve_namespace("", NO_ROBOT_YAML) == ""
    assert clearpath_namespace(_robot_yaml(tmp_path, "system: {}\n")) == ""
    with pytest.raises(ValueError, match="cannot read the namespace"):
        clearpath_namespace(_robot_yaml(tmp_path, "system: [unclosed\n"))


def test_respawn_is_off_unless_asked_for():
    assert not any(node.respawn for node in _plan().nodes)
    assert all(node.respawn for node in _plan(use_respawn=True).nodes)
    assert build_parser().parse_args(["bringup"]).use_respawn is False


def test_overrides_niceness_and_log_level_per_node():
    bringup = _plan(use_sim_time=True, autostart=True, log_level="debug")
    by_name = {node.name: node for node in bringup.nodes}
    assert tuple(by_name) == NAVIGATION_NODES
    assert "autostart:=true" in by_name["supervisor"].ros_arguments()
    assert "autostart:=true" not in by_name["row_detector"].ros_arguments()
    assert all("use_sim_time:=true" in node.ros_arguments() for node in bringup.nodes)
    assert all(node.ros_arguments()[-2:] == ["--log-level", "debug"] for node in bringup.nodes)
    assert by_name["target_detector"].prefix == "nice -n 5"
    assert by_name["nmpc_controller"].prefix is None
    assert all("autostart" not in " ".join(node.ros_arguments()) for node in _plan().nodes)


def test_the_fast_dds_profile_is_ours_unless_one_is_chosen():
    ours = plan(BringupArguments(), share=REPOSITORY, environment={},
                robot_yaml=NO_ROBOT_YAML).environment
    assert ours == {FASTDDS_PROFILE_VARIABLE: str(REPOSITORY / "config" /
                                                  "fastdds_large_clouds.xml")}
    assert plan(BringupArguments(), share=REPOSITORY, robot_yaml=NO_ROBOT_YAML,
                environment={FASTDDS_PROFILE_VARIABLE: "/opt/x.xml"}).environment == {}


def test_flags_and_file_lists_parse_as_both_front_ends_spell_them():
    assert parse_flag("true") and parse_flag("True") and not parse_flag("false")
    with pytest.raises(ValueError):
        parse_flag("maybe")
    assert split_files("a.yaml, b.yaml") == (Path("a.yaml"), Path("b.yaml"))
    assert split_files("") == ()
    with pytest.raises(ValueError, match="robot must be one of"):
        BringupArguments(robot="tractor")


class _LaunchConfiguration:
    def __init__(self, name: str) -> None:
        self.name = name

    def perform(self, context: dict[str, str]) -> str:
        return context[self.name]


def _load_launch_file(share: Path) -> types.ModuleType:
    """launch/navigation.launch.py with stand-ins for launch, launch_ros and ament_index,
    which apt ROS has and PyPI does not: each records what it was given."""

    def recorder(kind: str):
        return lambda *arguments, **options: types.SimpleNamespace(
            kind=kind, arguments=arguments, options=options)

    fakes = {
        "launch": types.SimpleNamespace(LaunchDescription=lambda items: items),
        "launch.actions": types.SimpleNamespace(
            DeclareLaunchArgument=recorder("argument"), OpaqueFunction=recorder("opaque"),
            RegisterEventHandler=recorder("handler"), Shutdown=recorder("shutdown")),
        "launch.event_handlers": types.SimpleNamespace(OnProcessExit=recorder("on_exit")),
        "launch.substitutions": types.SimpleNamespace(LaunchConfiguration=_LaunchConfiguration),
        "launch_ros.actions": types.SimpleNamespace(Node=recorder("node")),
        "ament_index_python.packages": types.SimpleNamespace(
            get_package_share_directory=lambda package: str(share)),
    }
    saved = {name: sys.modules.get(name) for name in fakes}
    sys.modules.update(fakes)  # type: ignore[arg-type]
    try:
        spec = importlib.util.spec_from_file_location(
            "navigation_launch", REPOSITORY / "launch" / "navigation.launch.py")
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module
    finally:
        for name, previous in saved.items():
            if previous is None:
                sys.modules.pop(name, None)
            else:
                sys.modules[name] = previous


def test_the_launch_file_takes_the_cli_arguments_and_starts_the_same_plan(tmp_path,
                                                                           monkeypatch):
    monkeypatch.delenv(FASTDDS_PROFILE_VARIABLE, raising=False)
    launch_file = _load_launch_file(REPOSITORY)
    *declared, opaque = launch_file.generate_launch_description()
    defaults = {item.arguments[0]: item.options["default_value"] for item in declared}
    bringup_parser = build_parser()._subparsers._group_actions[0].choices["bringup"]
    cli_options = {action.dest for action in bringup_parser._actions if action.dest != "help"}
    assert set(defaults) == cli_options
    cli = build_parser().parse_args(["bringup"])
    assert defaults["robot"] == cli.robot and defaults["log_level"] == cli.log_level
    assert parse_flag(defaults["use_respawn"]) is cli.use_respawn is False
    assert parse_flag(defaults["use_sim_time"]) is cli.use_sim_time is False

    extra = tmp_path / "extra.yaml"
    extra.write_text("/**:\n  ros__parameters: {}\n")
    context = {**defaults, "robot": "husky", "namespace": "a200_0000",
               "params_file": str(extra), "autostart": "true"}
    actions = opaque.options["function"](context)
    nodes = [action for action in actions if action.kind == "node"]
    handlers = [action.arguments[0] for action in actions if action.kind == "handler"]
    expected = plan(BringupArguments(robot="husky", namespace="a200_0000",
                                     params_files=(extra,), autostart=True),
                    share=REPOSITORY)
    assert [node.options["name"] for node in nodes] == list(NAVIGATION_NODES)
    for node, launch in zip(nodes, expected.nodes, strict=True):
        assert node.options["executable"] == launch.name
        assert node.options["namespace"] == "a200_0000"
        assert node.options["ros_arguments"] == launch.ros_arguments(with_namespace=False)
        assert node.options["respawn"] is False
        assert node.options["prefix"] == launch.prefix
        assert node.options["additional_env"] == dict(expected.environment)

    # A node refusing its parameters (exit code 2) shuts the launch down, as the CLI stops.
    assert [handler.options["target_action"] for handler in handlers] == nodes
    on_exit = handlers[0].options["on_exit"]
    refused = types.SimpleNamespace(returncode=2, action=types.SimpleNamespace(name="nmpc"))
    assert [action.kind for action in on_exit(refused, context)] == ["shutdown"]
    assert on_exit(types.SimpleNamespace(returncode=-9, action=refused.action), context) == []
