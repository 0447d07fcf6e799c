"""What the offline pipeline is configured with: the row detector's and the NMPC controller's
parameters from one ROS 2 parameters file, on top of their declared defaults and checked as
the nodes check them."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from vineyard_nav.core.nmpc_controller import NmpcController
from vineyard_nav.core.row_fitting import RowFitter
from vineyard_nav.parameters import check_all, defaults
from vineyard_nav.tools.bags.bag_io import InputError


def load_parameter_file(path: Path | None, node: str) -> dict[str, Any]:
    """The `/**` section, then the node's own (`/**/node`, `node`, `/ns/node`), merged."""
    if path is None:
        return {}
    if not Path(path).is_file():
        raise InputError(f"no parameters file {path}")
    try:
        document = yaml.safe_load(Path(path).read_text())
    except yaml.YAMLError as error:
        raise InputError(f"parameters file {path} is not valid YAML: {error}") from error
    if not isinstance(document, dict):
        raise InputError(f"parameters file {path} is not a ROS 2 parameters file")
    ordered = [key for key in document if key == "/**"]
    ordered += [key for key in document if key != "/**" and str(key).rsplit("/", 1)[-1] == node]
    values: dict[str, Any] = {}
    for key in ordered:
        section = document[key]
        if isinstance(section, dict) and isinstance(section.get("ros__parameters"), dict):
            values.update(section["ros__parameters"])
    return values


def node_values(specs, path: Path | None, node: str) -> dict[str, Any]:
    """The node's declared defaults with the file's values on top, checked like the node."""
    values = defaults(specs)
    names = set(values)
    values.update({k: v for k, v in load_parameter_file(path, node).items() if k in names})
    reasons = check_all(specs, values)
    if reasons:
        raise InputError(f"parameters file {path}: {'; '.join(reasons)}")
    return values


@dataclass(frozen=True)
class Settings:
    """Everything the offline pipeline is configured with, from one parameters file."""

    detector: dict[str, Any]
    controller: dict[str, Any]
    params_path: Path | None

    @classmethod
    def load(cls, path: Path | None) -> Settings:
        from vineyard_nav.nodes import nmpc_controller, row_detector

        detector = node_values(row_detector.SPECS, path, "row_detector")
        controller = node_values(nmpc_controller.SPECS, path, "nmpc_controller")
        try:
            row_detector.fitter_config(detector)
            nmpc_controller.nmpc_config(controller)
        except ValueError as error:
            raise InputError(f"parameters file {path}: {error}") from error
        return cls(detector, controller, path)

    def row_fitter(self) -> RowFitter:
        from vineyard_nav.nodes.row_detector import fitter_config

        return RowFitter(fitter_config(self.detector))

    def nmpc_controller(self) -> NmpcController:
        from vineyard_nav.nodes.nmpc_controller import nmpc_config

        return NmpcController(nmpc_config(self.controller))
