"""Fuzzing the two parsers of untrusted data: the cloud decoder and the row fitter.

Each input either gives a valid result or a ValueError naming the problem; never another
exception, a hang, or a non-finite lane.
"""

import array

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from sensor_msgs.msg import PointCloud2, PointField

from vineyard_nav.core.cloud_codec import decode_cloud
from vineyard_nav.core.geometry import RowStatus
from vineyard_nav.core.row_fitting import RowFitter
from vineyard_nav.core.transforms import camera_to_base_matrix

NAMES = ("x", "y", "z", "rgb", "intensity", "ring", "x")  # "x" twice: duplicated fields
FIELD = st.tuples(st.sampled_from(NAMES), st.integers(-4, 40), st.integers(0, 10),
                  st.integers(-1, 3))


@st.composite
def clouds(draw):
    message = PointCloud2()
    message.fields = [PointField(name=n, offset=max(o, 0), datatype=max(d, 0), count=max(c, 0))
                      for n, o, d, c in draw(st.lists(FIELD, max_size=6))]
    message.width = draw(st.integers(0, 40))
    message.height = draw(st.integers(0, 4))
    message.point_step = draw(st.integers(0, 48))
    message.row_step = draw(st.one_of(st.just(message.width * message.point_step),
                                      st.integers(0, 2000)))
    length = draw(st.one_of(st.just(message.row_step * message.height), st.integers(0, 4000)))
    payload = draw(st.binary(min_size=min(length, 64), max_size=min(length, 64)))
    data = (payload * (length // max(len(payload), 1) + 1))[:length] if payload else bytes(
        length)
    message.data = array.array("B", data)
    message.is_bigendian = draw(st.booleans())
    return message


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(clouds())
def test_decoder_returns_finite_points_or_a_value_error(message):
    try:
        decoded = decode_cloud(message, with_colour=True)
    except ValueError as error:
        assert str(error)
        return
    assert decoded.xyz.ndim == 2 and decoded.xyz.shape[1] == 3
    assert np.isfinite(decoded.xyz).all()
    assert decoded.total_points == message.width * message.height
    if decoded.rgb is not None:
        assert decoded.rgb.shape == decoded.xyz.shape


SPECIAL = st.sampled_from([np.nan, np.inf, -np.inf, 1e30, -1e30, 0.0])
COORDINATE = st.one_of(st.floats(-20, 20, allow_nan=False), SPECIAL)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(COORDINATE, COORDINATE, COORDINATE), max_size=400),
       st.booleans())
def test_fitter_gives_a_status_and_finite_lanes_on_any_cloud(points, camera_frame):
    cloud = np.array(points, dtype=np.float32).reshape(-1, 3)
    fitter = RowFitter()
    if camera_frame:
        result = fitter.fit_camera(cloud, camera_to_base_matrix(0.2, 0, 0.45, 0, 0, 0))
    else:
        result = fitter.fit(cloud)
    assert isinstance(result.status, RowStatus)
    if result.status.has_lane:
        assert result.lane is not None and result.lane.is_finite()
    assert np.isfinite(result.obstacle_points).all()


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 3), st.floats(0.0, 1.0))
def test_fitter_on_huge_and_degenerate_clouds(seed, duplicate_fraction):
    rng = np.random.default_rng(seed)
    cloud = rng.uniform(-100, 100, size=(200_000, 3)).astype(np.float32)
    count = int(duplicate_fraction * len(cloud))
    cloud[:count] = cloud[0]  # many identical points
    result = RowFitter().fit(cloud)
    assert isinstance(result.status, RowStatus)
