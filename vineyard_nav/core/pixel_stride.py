"""How many pixels of an organised frame (a depth image, an ordered cloud) a consumer reads.

The row fitter's thresholds (points per voxel, border evidence, the blind-view fractions) are
tuned on the D455 at 424x240; the collision guard needs a few centimetres between points at
its braking range, not every pixel. At the driver's default 848x480 both would otherwise
decode four times the pixels they use. A stride taken along both image axes keeps the
angular spacing even, which the evenly thinned flat array of a full decode does not (every
tenth pixel of a row-major 848-wide image is a column pattern), and it is chosen before the
decode, so the skipped pixels cost nothing.
"""

from __future__ import annotations

import math

# The frame the row fitter is tuned on: a D455 depth stream at 424x240.
FITTER_PIXELS = 424 * 240
# The largest stride the nodes accept (the depth_stride parameter's range).
MAX_STRIDE = 8


def pixel_stride(width: int, height: int, budget: int, configured: int = 0) -> int:
    """The stride along both axes for a width x height frame: `configured` when set (>= 1),
    else the largest that still leaves at least `budget` pixels (1 for a frame at or under
    the budget, 2 for 848x480 against the fitter's 424x240, 3 against the guard's 40 000).
    """
    if configured >= 1:
        return int(configured)
    if width <= 0 or height <= 0 or budget <= 0:
        return 1
    return int(min(max(math.floor(math.sqrt(width * height / budget)), 1), MAX_STRIDE))


def point_stride(points: int, budget: int, configured: int = 0) -> int:
    """The stride over an unorganised cloud's points (realsense2_camera's default cloud,
    a lidar sweep): every n-th point in the driver's order, so that at least `budget`
    remain; a configured pixel stride n reads every n*n-th. The collision guard takes
    every n-th point of a frame above its budget anyway: decoding only those is the same
    view for less work."""
    if configured >= 1:
        return int(configured) ** 2
    if points <= 0 or budget <= 0:
        return 1
    return int(min(max(points // budget, 1), MAX_STRIDE * MAX_STRIDE))


def strided_pixels(width: int, height: int, stride: int) -> int:
    """Pixels a stride along both axes reads from a width x height frame."""
    return len(range(0, width, stride)) * len(range(0, height, stride))
