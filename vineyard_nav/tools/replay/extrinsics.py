"""Where the camera sits on the rover: the bag's /tf_static chain to the base frame when
there is one, else the camera_* parameters the nodes take the mount from."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from vineyard_nav.core.transforms import (
    OPTICAL_TO_BODY,
    camera_to_base_matrix,
    is_optical_frame,
    rpy_from_rotation,
)
from vineyard_nav.tools.bags.bag_io import chain_to_base
from vineyard_nav.tools.replay.settings import Settings


@dataclass(frozen=True)
class Extrinsics:
    """base<-frame for each frame id the stream uses, and where it came from."""

    transforms: dict[str, tuple[str, np.ndarray]]
    settings: Settings
    cache: dict[str, tuple[np.ndarray, str]] = field(default_factory=dict)

    def matrix(self, frame_id: str) -> tuple[np.ndarray, str]:
        if frame_id not in self.cache:
            base = self.settings.detector["base_frame"]
            chained = chain_to_base(self.transforms, base, frame_id)
            if chained is not None:
                self.cache[frame_id] = (chained, "tf_static")
            else:
                mount = [self.settings.detector[f"camera_{axis}"]
                         for axis in ("x", "y", "z", "roll", "pitch", "yaw")]
                origin = (f"parameters {self.settings.params_path}"
                          if self.settings.params_path else "default camera_* parameters")
                self.cache[frame_id] = (camera_to_base_matrix(
                    *mount, optical=is_optical_frame(frame_id)), origin)
        return self.cache[frame_id]


def mount_parameters(matrix: np.ndarray, optical: bool) -> dict[str, float]:
    """camera_x..camera_yaw that reproduce a base<-frame transform (the nodes' parameters)."""
    rotation = matrix[:3, :3] @ OPTICAL_TO_BODY.T if optical else matrix[:3, :3]
    roll, pitch, yaw = rpy_from_rotation(rotation)
    values = dict(zip(("x", "y", "z"), (float(v) for v in matrix[:3, 3]), strict=True))
    values.update(roll=roll, pitch=pitch, yaw=yaw)
    return {f"camera_{k}": round(v, 6) + 0.0 for k, v in values.items()}
