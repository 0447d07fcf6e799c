"""What the live loop tells the nodes about a scenario: a lidar rover's every sensor reader
listens to the lidar, in its own section (config/sim.yaml names each node's camera topic
there, and a node's own section beats /**)."""

from types import SimpleNamespace

import yaml

from vineyard_nav.paths import config_file, scenario_file
from vineyard_nav.sim.scenario import Scenario
from vineyard_nav.tools.evaluation.closed_loop import SENSOR_READERS, scenario_parameters

MOUNT = SimpleNamespace(x=0.2, y=0.0, z=0.45, roll=0.0, pitch=0.0, yaw=0.0)


def test_every_sensor_reader_of_a_lidar_rover_listens_to_the_lidar():
    scenario = Scenario.from_yaml(scenario_file("lidar_off_heading"))
    parameters = scenario_parameters(scenario, MOUNT)
    sim = yaml.safe_load(config_file("sim").read_text())
    for node in SENSOR_READERS:
        section = parameters[f"/**/{node}"]
        assert section["cloud_topic"] == "/velodyne_points", node
    assert parameters["/**"]["camera_frame"] == "velodyne"
    # The nodes sim.yaml points at the camera in their own section are all covered.
    cameras = {key.split("/")[-1] for key, value in sim.items()
               if "cloud_topic" in value.get("ros__parameters", {})}
    assert cameras <= set(SENSOR_READERS)


def test_a_camera_rover_keeps_the_camera_topics_of_sim_yaml():
    parameters = scenario_parameters(Scenario.from_yaml(scenario_file("straight_1p5")), MOUNT)
    assert all("cloud_topic" not in values for values in parameters.values())
