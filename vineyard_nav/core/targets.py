"""Target object detection (fruit boxes) from colour, for the paper's target approach task.

The paper leaves the detector open ("a generic Object Detection visual algorithm could be
adopted"); saturated red/orange crates stand out from a vineyard's greens, browns and greys by
colour alone, so a colour threshold plus 3D size gating is enough and costs a few milliseconds.

Two entry points share one back end:
  - a coloured point cloud already in base_link (x forward, y left, z up);
  - a colour image with an aligned depth image, segmented in 2D (HSV threshold, morphology,
    contours) and back-projected through the pinhole intrinsics into base_link.
The colour test runs on the whole input first, vectorised, so that only the few matching points
reach the clustering and the per-object measurements.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from vineyard_nav.core.depth import Intrinsics
from vineyard_nav.core.settings import check_settings, setting
from vineyard_nav.core.target_clusters import (
    ClusterShape,
    Group,
    clusters,
    indices_within,
    measure,
    near_layer_median,
    points_near,
    size_ratio,
)
from vineyard_nav.core.transforms import transform_points

# Ground points under a box edge must not count as "non-box" colour inside its bounding box.
_PURITY_GROUND_CLEARANCE = 0.05
# Fragments smaller than this are noise, not pieces of a crate's top or side.
_FRAGMENT_POINTS = 3
# Fragments merge while their union is at most this multiple of the expected footprint.
_MERGE_SLACK = 1.25
# Points this far outside the plausible height band can only be noise or sky.
_HEIGHT_SLACK = 0.5
# A blob's pixels farther than this from its median depth are background seen through edges.
_BLOB_DEPTH_BAND = 0.5


@dataclass(frozen=True, slots=True)
class TargetDetection:
    """One target object in base_link.

    position is the centre of the object's robust bounding box, not the mean of its points: a
    camera sees the near faces only, and the mean would be pulled toward the rover. Where the
    visible points are shorter than the expected size along x or y, the box is completed on
    the side hidden from the camera. size is that box's axis-aligned extent (dx, dy, dz) in
    base_link.
    """

    position: tuple[float, float, float]
    size: tuple[float, float, float]
    confidence: float
    point_count: int

    def is_finite(self) -> bool:
        values = (*self.position, *self.size, self.confidence)
        return all(math.isfinite(value) for value in values)


def by_confidence(detections: list[TargetDetection]) -> list[TargetDetection]:
    """The detections, most confident first."""
    return sorted(detections, key=lambda detection: -detection.confidence)


@dataclass(frozen=True, slots=True)
class TargetDetectorConfig:
    """Colour, clustering and gating parameters; defaults suit 0.5 x 0.35 x 0.3 m red crates.

    Hues are in degrees on [0, 360); a range whose low end exceeds its high end wraps through
    0, which is how red (around 350-10 degrees) is expressed. Saturation and value are in [0, 1].
    Heights are measured from ground_height, the ground's z in base_link. expected_size is
    (along the row ~ x, across ~ y, height): crates sit aligned with the row, and the rover
    drives along it, which is how the hidden depth of a crate is completed. viewpoint is the
    camera's (x, y) in base_link for the cloud path (the image path reads it from its
    camera_to_base), used to complete objects on the side the camera cannot see.
    """

    hue_ranges: tuple[tuple[float, float], ...] = ((340.0, 40.0),)
    minimum_saturation: float = setting(
        0.7, "Least saturation of a target pixel [0, 1]: crates are saturated, foliage in "
        "shade and soil are not.", minimum=0.0, maximum=1.0)
    minimum_value: float = setting(
        0.3, "Least brightness of a target pixel [0, 1]: dark pixels have no reliable hue.",
        minimum=0.0, maximum=1.0)
    maximum_range: float = setting(
        8.0, "Target-coloured points further than this from base_link [m] are ignored: depth "
        "noise grows with the square of the range.", minimum=0.5, maximum=30.0)
    voxel_size: float = setting(
        0.05, "Voxel edge of the clustering [m]: points in touching voxels belong to one "
        "object.", minimum=0.005, maximum=0.5)
    minimum_points: int = setting(
        30, "Fewest points an object must have: fewer are a few red leaves or noise.",
        minimum=1, maximum=100_000)
    full_confidence_points: int = setting(
        300, "Points at which the count no longer lowers the confidence; at least "
        "minimum_points.", minimum=1, maximum=1_000_000)
    minimum_footprint: float = setting(
        0.15, "Shortest long side an object may have [m]: posts and trunks are narrower.",
        minimum=0.01, maximum=5.0)
    maximum_footprint: float = setting(
        0.9, "Longest long side an object may have [m], above minimum_footprint: walls and "
        "vehicles are longer.", minimum=0.02, maximum=10.0)
    maximum_height_extent: float = setting(
        0.7, "Tallest object [m]: posts and people are taller than a crate.",
        minimum=0.01, maximum=5.0)
    ground_height: float = setting(
        0.0, "The ground's z in base_link [m], which the height gates are measured from.",
        minimum=-2.0, maximum=2.0)
    maximum_bottom_height: float = setting(
        0.3, "An object's bottom must be at most this above the ground [m]: a target stands "
        "on the ground, things hanging on the wires do not.", minimum=-1.0, maximum=3.0)
    minimum_top_height: float = setting(
        0.1, "An object's top must be at least this above the ground [m]: flat red litter is "
        "not a target.", minimum=-1.0, maximum=3.0)
    maximum_top_height: float = setting(
        0.8, "An object's top must be at most this above the ground [m], above "
        "minimum_top_height.", minimum=0.01, maximum=5.0)
    expected_size: tuple[float, float, float] = (0.5, 0.35, 0.3)
    minimum_confidence: float = setting(
        0.2, "Objects below this confidence (count, colour purity and size scores) are not "
        "reported.", minimum=0.0, maximum=1.0)
    morphology_kernel: int = setting(
        5, "Odd pixel size of the opening that cleans the colour mask in the image path: "
        "larger removes bigger specks and rounds small targets away.", minimum=1, maximum=31)
    minimum_blob_pixels: int = setting(
        30, "Fewest pixels a colour blob must have in the image path.",
        minimum=1, maximum=1_000_000)
    viewpoint: tuple[float, float] = (0.25, 0.0)

    def validate(self) -> None:
        """Raise ValueError naming the first bad field, so a typo in YAML fails at start-up."""
        check_settings(self)
        if not self.hue_ranges:
            raise ValueError("hue_ranges must hold at least one (low, high) range")
        for hue_range in self.hue_ranges:
            if len(hue_range) != 2 or not all(0.0 <= h <= 360.0 for h in hue_range):
                raise ValueError(f"hue_ranges entries must be (low, high) in [0, 360], got "
                                 f"{hue_range}")
        if self.maximum_footprint <= self.minimum_footprint:
            raise ValueError("maximum_footprint must exceed minimum_footprint")
        if self.maximum_top_height <= self.minimum_top_height:
            raise ValueError("maximum_top_height must exceed minimum_top_height")
        if self.full_confidence_points < self.minimum_points:
            raise ValueError("full_confidence_points must be >= minimum_points")
        if len(self.expected_size) != 3 or not all(
                math.isfinite(s) and s > 0 for s in self.expected_size):
            raise ValueError(f"expected_size must be three positive extents, got "
                             f"{self.expected_size}")
        if self.morphology_kernel % 2 == 0:
            raise ValueError(f"morphology_kernel must be an odd pixel count, got "
                             f"{self.morphology_kernel}")
        if len(self.viewpoint) != 2 or not all(math.isfinite(v) for v in self.viewpoint):
            raise ValueError(f"viewpoint must be a finite (x, y), got {self.viewpoint}")


def hue_lookup_table(hue_ranges: tuple[tuple[float, float], ...]) -> np.ndarray:
    """Membership of OpenCV's full-range hue byte (0-255 for 0-360 degrees) in the ranges.

    A table turns the hue test, wrap-around included, into a single indexing operation.
    """
    degrees = np.arange(256) * (360.0 / 256.0)
    inside = np.zeros(256, dtype=bool)
    for low, high in hue_ranges:
        if low <= high:
            inside |= (degrees >= low) & (degrees <= high)
        else:
            inside |= (degrees >= low) | (degrees <= high)
    return inside


def _byte_runs(table: np.ndarray) -> list[tuple[int, int]]:
    """Contiguous (first, last) runs of True in a 256-entry table, for cv2.inRange."""
    padded = np.concatenate(([False], table, [False])).astype(np.int8)
    edges = np.diff(padded)
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
    return [(int(start), int(stop)) for start, stop in zip(starts, stops, strict=True)]


class TargetDetector:
    """Finds target objects in a coloured cloud or a colour + depth image pair."""

    def __init__(self, config: TargetDetectorConfig | None = None) -> None:
        self.config = config or TargetDetectorConfig()
        self.config.validate()
        saturation = math.ceil(self.config.minimum_saturation * 255.0)
        value = math.ceil(self.config.minimum_value * 255.0)
        self._hsv_bounds = [(np.array([low, saturation, value], np.uint8),
                             np.array([high, 255, 255], np.uint8))
                            for low, high in _byte_runs(hue_lookup_table(self.config.hue_ranges))]
        size = self.config.morphology_kernel
        self._kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size))

    # ----------------------------------------------------------------- colour
    def colour_mask(self, rgb: np.ndarray) -> np.ndarray:
        """Boolean mask of target-coloured pixels for any (..., 3) uint8 RGB array."""
        return self._colour_bytes(rgb).astype(bool)

    def _colour_bytes(self, rgb: np.ndarray) -> np.ndarray:
        """The colour test as a 0/255 uint8 mask shaped like rgb without its last axis.

        OpenCV converts and thresholds a single-row image of 100k pixels in about 0.2 ms, ten
        times faster than the same arithmetic in numpy.
        """
        rgb = np.ascontiguousarray(rgb, dtype=np.uint8)
        shape = rgb.shape[:-1]
        mask = np.zeros(shape, dtype=np.uint8).reshape(1, -1)
        if rgb.size == 0:
            return mask.reshape(shape)
        hsv = cv2.cvtColor(rgb.reshape(1, -1, 3), cv2.COLOR_RGB2HSV_FULL)
        for low, high in self._hsv_bounds:
            mask |= cv2.inRange(hsv, low, high)
        return mask.reshape(shape)

    # ------------------------------------------------------------------ cloud
    def detect_in_cloud(self, xyz: np.ndarray, rgb: np.ndarray,
                        sensor_to_base: np.ndarray | None = None) -> list[TargetDetection]:
        """Detections from (N, 3) points and their (N, 3) uint8 RGB colours.

        The points are in base_link, or in a sensor frame given its 4x4 sensor_to_base: then
        only the target-coloured points are moved, and the rest only when an object is found
        (a whole 424x240 frame took 1.3 ms to transform, four times the detection itself).
        """
        xyz = np.asarray(xyz)
        rgb = np.asarray(rgb)
        if xyz.ndim != 2 or xyz.shape[1] != 3:
            raise ValueError(f"xyz must be (N, 3), got {xyz.shape}")
        if rgb.shape != xyz.shape:
            raise ValueError(f"rgb must be (N, 3) like xyz {xyz.shape}, got {rgb.shape}")
        colour_bytes = self._colour_bytes(rgb)
        candidates = np.asarray(xyz[np.flatnonzero(colour_bytes)], dtype=np.float64)
        if sensor_to_base is not None:
            candidates = transform_points(candidates, sensor_to_base)
        candidates = candidates[self._usable(candidates)]
        shapes = [shape for shape in self._objects(candidates) if self._passes_gates(shape)]
        if not shapes:
            return []
        if sensor_to_base is not None:
            xyz = transform_points(xyz, sensor_to_base)
        nearby = points_near(xyz, shapes)
        nearby_points, nearby_colours = xyz[nearby], colour_bytes[nearby]
        viewpoint = np.asarray(self.config.viewpoint, dtype=np.float64)
        detections = []
        for shape in shapes:
            purity = self._cloud_purity(nearby_points, nearby_colours, shape)
            detection = self._detection(shape, purity, viewpoint)
            if detection is not None:
                detections.append(detection)
        return by_confidence(detections)

    def _cloud_purity(self, xyz: np.ndarray, colour_bytes: np.ndarray,
                      shape: ClusterShape) -> float:
        """Share of all cloud points inside the object's box that have the target colour.

        A crate seen from outside is a solid colour; a red-ish patch mixed with leaves (autumn
        foliage, a ribbon on the wire) is not.
        """
        low, high = shape.low.copy(), shape.high
        low[2] = max(low[2], self.config.ground_height + _PURITY_GROUND_CLEARANCE)
        inside = indices_within(xyz, low, high)
        if len(inside) == 0:
            return 1.0
        return float(np.count_nonzero(colour_bytes[inside])) / len(inside)

    # ------------------------------------------------------------------ image
    def detect_in_image(
        self,
        colour: np.ndarray,
        depth_metres: np.ndarray,
        intrinsics: Intrinsics,
        camera_to_base: np.ndarray,
        encoding: str = "rgb8",
    ) -> list[TargetDetection]:
        """Detections from an (H, W, 3) colour image and the depth image aligned to it.

        depth is in metres (NaN or 0 where invalid), in the optical frame of the colour camera
        (z forward, x right, y down); camera_to_base is the 4x4 transform of that frame into
        base_link.
        """
        rgb = self._as_rgb(colour, encoding)
        depth = np.asarray(depth_metres, dtype=np.float32)
        if depth.shape != rgb.shape[:2]:
            raise ValueError(f"depth {depth.shape} and colour {rgb.shape[:2]} sizes differ")
        matrix = np.asarray(camera_to_base, dtype=np.float64)
        if matrix.shape != (4, 4) or not np.all(np.isfinite(matrix)):
            raise ValueError("camera_to_base must be a finite 4x4 matrix")
        intrinsics.validate()
        raw = self._colour_bytes(rgb)
        cleaned = cv2.morphologyEx(raw, cv2.MORPH_OPEN, self._kernel)
        cleaned = cv2.morphologyEx(cleaned, cv2.MORPH_CLOSE, self._kernel)
        contours, _ = cv2.findContours(cleaned, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        detections = []
        for contour in contours:
            detection = self._blob_detection(contour, raw, depth, intrinsics, matrix)
            if detection is not None:
                detections.append(detection)
        return by_confidence(detections)

    @staticmethod
    def _as_rgb(colour: np.ndarray, encoding: str) -> np.ndarray:
        colour = np.asarray(colour)
        if colour.ndim != 3 or colour.shape[2] != 3 or colour.dtype != np.uint8:
            raise ValueError(f"colour must be an (H, W, 3) uint8 image, got {colour.shape} "
                             f"{colour.dtype}")
        if encoding == "rgb8":
            return colour
        if encoding == "bgr8":
            return colour[:, :, ::-1]
        raise ValueError(f"unsupported colour encoding '{encoding}' (rgb8 or bgr8)")

    def _blob_detection(
        self,
        contour: np.ndarray,
        raw_mask: np.ndarray,
        depth: np.ndarray,
        intrinsics: Intrinsics,
        camera_to_base: np.ndarray,
    ) -> TargetDetection | None:
        """Back-project one colour blob and measure it like a cloud cluster."""
        left, top, width, height = cv2.boundingRect(contour)
        blob = np.zeros((height, width), dtype=np.uint8)
        cv2.drawContours(blob, [contour], -1, 1, thickness=cv2.FILLED, offset=(-left, -top))
        window = (slice(top, top + height), slice(left, left + width))
        inside = blob.astype(bool)
        area = int(np.count_nonzero(inside))
        if area < self.config.minimum_blob_pixels:
            return None
        coloured = inside & (raw_mask[window] > 0)
        purity = float(np.count_nonzero(coloured)) / area
        ranges = depth[window]
        valid = coloured & np.isfinite(ranges) & (ranges > 0.0)
        if np.count_nonzero(valid) < self.config.minimum_points:
            return None
        rows, columns = np.nonzero(valid)
        z = ranges[rows, columns].astype(np.float64)
        keep = np.abs(z - np.median(z)) <= _BLOB_DEPTH_BAND
        rows, columns, z = rows[keep], columns[keep], z[keep]
        optical = np.column_stack((
            (columns + left - intrinsics.cx) * z / intrinsics.fx,
            (rows + top - intrinsics.cy) * z / intrinsics.fy,
            z,
        ))
        points = transform_points(optical, camera_to_base)
        points = points[self._usable(points)]
        objects = self._objects(points)
        if not objects:
            return None
        shape = max(objects, key=lambda candidate: candidate.point_count)
        if not self._passes_gates(shape):
            return None
        return self._detection(shape, purity, camera_to_base[:2, 3])

    # ------------------------------------------------------------- clustering
    def _objects(self, points: np.ndarray) -> list[ClusterShape]:
        """Clusters of target-coloured points, with the fragments of one object merged.

        From a few metres, a camera 0.45 m up sees a crate's top at a grazing angle: its pixel
        rows land 0.2-0.45 m apart, so the top and inner side come out as fragments apart from
        the front face. Fragments merge while together they still fit in one expected object;
        two crates side by side do not.
        """
        config = self.config
        groups: list[Group] = []
        fragments = clusters(points, config.voxel_size, _FRAGMENT_POINTS)
        for fragment in sorted(fragments, key=len, reverse=True):
            shape = measure(fragment, config.voxel_size)
            for group in groups:
                low, high = np.minimum(group.low, shape.low), np.maximum(group.high, shape.high)
                if self._fits_one_object(high - low):
                    group.low, group.high = low, high
                    group.parts.append(fragment)
                    break
            else:
                groups.append(Group(shape.low, shape.high, [fragment], shape))
        objects = []
        for group in groups:
            count = sum(len(part) for part in group.parts)
            if count < config.minimum_points:
                continue
            if len(group.parts) == 1:
                objects.append(group.first)
            else:
                objects.append(measure(np.concatenate(group.parts), config.voxel_size))
        return objects

    def _fits_one_object(self, extent: np.ndarray) -> bool:
        expected_long, expected_short = sorted(self.config.expected_size[:2], reverse=True)
        long_side, short_side = sorted(extent[:2], reverse=True)
        slack = self.config.voxel_size
        return bool(long_side <= _MERGE_SLACK * expected_long + slack
                    and short_side <= _MERGE_SLACK * expected_short + slack)

    # ------------------------------------------------------ gating and scoring
    def _usable(self, points: np.ndarray) -> np.ndarray:
        """Finite points within the range and the height band where a target can be."""
        config = self.config
        finite = np.all(np.isfinite(points), axis=1)
        horizontal = np.hypot(points[:, 0], points[:, 1])
        height = points[:, 2] - config.ground_height
        ceiling = config.maximum_top_height + _HEIGHT_SLACK
        in_band = (height >= -_HEIGHT_SLACK) & (height <= ceiling)
        return finite & (horizontal <= config.maximum_range) & in_band

    def _passes_gates(self, shape: ClusterShape) -> bool:
        """Size and shape gates: rejects posts, trunks, walls and things hanging on wires."""
        config = self.config
        bottom = shape.low[2] - config.ground_height
        top = shape.high[2] - config.ground_height
        return bool(
            config.minimum_footprint <= shape.long_side <= config.maximum_footprint
            and shape.height <= config.maximum_height_extent
            and bottom <= config.maximum_bottom_height
            and config.minimum_top_height <= top <= config.maximum_top_height
        )

    def _detection(self, shape: ClusterShape, purity: float,
                   viewpoint: np.ndarray) -> TargetDetection | None:
        """Confidence is the geometric mean of count, purity and size scores: any one at zero
        means "not a target", and no single strong cue can hide a missing one. The size score
        uses what was measured; position and size use the completed object."""
        config = self.config
        count_score = min(1.0, shape.point_count / config.full_confidence_points)
        expected_long, expected_short = sorted(config.expected_size[:2], reverse=True)
        size_score = (size_ratio(shape.long_side, expected_long)
                      * size_ratio(shape.short_side, expected_short)
                      * size_ratio(shape.height, config.expected_size[2])) ** (1.0 / 3.0)
        confidence = (count_score * min(max(purity, 0.0), 1.0) * size_score) ** (1.0 / 3.0)
        if not math.isfinite(confidence) or confidence < config.minimum_confidence:
            return None
        low, high = self._completed(shape, viewpoint)
        centre, extent = 0.5 * (low + high), high - low
        return TargetDetection(
            position=(float(centre[0]), float(centre[1]), float(centre[2])),
            size=(float(extent[0]), float(extent[1]), float(extent[2])),
            confidence=float(confidence),
            point_count=shape.point_count,
        )


    def _completed(self, shape: ClusterShape, viewpoint: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
        """Bounds grown to the expected size on the sides hidden from the camera.

        From 4 m a crate is mostly its front face: the bounding box centre would sit on that
        face, a quarter metre short. A camera never sees the far side of an opaque box, so an
        axis measured shorter than expected is extended away from the viewpoint (and down to
        the ground, for the height), never toward the camera. The extension starts from the
        near face's median, not its noisy extreme: at 5 m, depth noise is 5 cm RMS.
        """
        config = self.config
        low, high = shape.low.copy(), shape.high.copy()
        for axis in (0, 1):
            expected = config.expected_size[axis]
            if high[axis] - low[axis] >= expected:
                continue
            coordinates = shape.points[:, axis]
            if 0.5 * (low[axis] + high[axis]) >= viewpoint[axis]:
                near = near_layer_median(coordinates, low[axis], config.voxel_size)
                low[axis], high[axis] = near, near + expected
            else:
                near = -near_layer_median(-coordinates, -high[axis], config.voxel_size)
                low[axis], high[axis] = near - expected, near
        floor = max(config.ground_height, high[2] - config.expected_size[2])
        low[2] = min(low[2], floor)
        return low, high


