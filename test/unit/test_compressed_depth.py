"""compressedDepth (image_transport) decoding and encoding, checked against the wire layout of
compressed_depth_image_transport's codec.cpp byte by byte, not only against our own encoder."""

from __future__ import annotations

import struct
from types import SimpleNamespace

import cv2
import numpy as np
import pytest
from sensor_msgs.msg import CompressedImage

from vineyard_nav.core.compressed_depth import (
    HEADER_BYTES,
    INV_DEPTH,
    decode_compressed_depth,
    encode_compressed_depth,
    is_compressed_depth,
    parse_format,
    quantisation,
)
from vineyard_nav.core.depth import without_origin_points
from vineyard_nav.core.rvl import decode_rvl, decode_rvl_image, encode_rvl


def message(format_text: str, data: bytes) -> SimpleNamespace:
    return SimpleNamespace(format=format_text, data=data)


def png16(image: np.ndarray) -> bytes:
    ok, encoded = cv2.imencode(".png", image.astype(np.uint16))
    assert ok
    return encoded.tobytes()


def test_16uc1_written_by_hand_decodes_to_metres_and_ignores_the_unset_parameters():
    millimetres = np.array([[0, 1000, 2500], [65535, 423, 7]], dtype=np.uint16)
    # The plugin leaves depthParam unset for 16UC1: garbage there must not matter.
    data = struct.pack("<iff", INV_DEPTH, 1e30, -7.0) + png16(millimetres)
    depth, depth_format = decode_compressed_depth(message("16UC1; compressedDepth png", data))
    assert (depth_format.encoding, depth_format.codec) == ("16UC1", "png")
    assert depth.dtype == np.float32 and depth.shape == (2, 3)
    np.testing.assert_allclose(depth, millimetres * np.float32(0.001), rtol=1e-7)


def test_32fc1_inverse_depth_written_by_hand_follows_codec_cpp():
    quant_a, quant_b = 100.0 * 101.0, 1.0 - 100.0 * 101.0 / 10.0  # the publisher defaults
    metres = np.array([[1.0, 2.0], [4.5, 9.0]], dtype=np.float32)
    quantised = (np.float32(quant_a) / metres + np.float32(quant_b)).astype(np.uint16)
    quantised[0, 1] = 0  # no data
    data = struct.pack("<iff", INV_DEPTH, quant_a, quant_b) + png16(quantised)
    depth, _ = decode_compressed_depth(message("32FC1; compressedDepth png", data))
    expected = np.float32(quant_a) / (quantised.astype(np.float32) - np.float32(quant_b))
    assert np.isnan(depth[0, 1])
    np.testing.assert_allclose(depth[[0, 1, 1], [0, 0, 1]], expected[[0, 1, 1], [0, 0, 1]])
    # Quantisation steps are about depth^2 / A: millimetres at 1 m, 8 mm at 9 m.
    np.testing.assert_allclose(depth[[0, 1, 1], [0, 0, 1]], [1.0, 4.5, 9.0], atol=0.01)


def test_header_is_twelve_bytes_enum_then_two_floats():
    format_text, data = encode_compressed_depth(np.full((4, 5), 1234, np.uint16))
    assert format_text == "16UC1; compressedDepth png" and HEADER_BYTES == 12
    assert struct.unpack_from("<i", data, 0)[0] == INV_DEPTH == 0
    assert data[12:20] == b"\x89PNG\r\n\x1a\n"
    decoded = cv2.imdecode(np.frombuffer(data[12:], np.uint8), cv2.IMREAD_UNCHANGED)
    assert decoded.dtype == np.uint16 and (decoded == 1234).all()
    format_text, data = encode_compressed_depth(np.full((4, 5), 2.0, np.float32), "32FC1",
                                                depth_max=8.0, depth_quantization=50.0)
    assert format_text == "32FC1; compressedDepth png"
    _, quant_a, quant_b = struct.unpack_from("<iff", data, 0)
    assert quant_a == pytest.approx(50.0 * 51.0) and quant_b == pytest.approx(1 - 2550.0 / 8.0)
    assert (quant_a, quant_b) == pytest.approx(quantisation(8.0, 50.0))


def test_round_trips_on_an_rclpy_message():
    rng = np.random.default_rng(4)
    millimetres = rng.integers(0, 9000, size=(24, 42)).astype(np.uint16)
    format_text, data = encode_compressed_depth(millimetres)
    image = CompressedImage(format=format_text)
    image.data = data
    depth, _ = decode_compressed_depth(image)
    np.testing.assert_array_equal(np.round(depth * 1000).astype(np.uint16), millimetres)

    metres = rng.uniform(0.3, 9.5, size=(24, 42)).astype(np.float32)
    metres[3, 4], metres[5, 6], metres[7, 8] = np.nan, 0.0, 12.0  # none, none, beyond max
    image.format, image.data = encode_compressed_depth(metres, "32FC1")
    depth, _ = decode_compressed_depth(image)
    assert np.isnan(depth[[3, 5, 7], [4, 6, 8]]).all()
    valid = np.isfinite(metres) & (metres > 0) & (metres < 10.0)
    assert np.isfinite(depth[valid]).all()
    # One quantisation step of inverse depth: |d depth| <= depth^2 / A.
    assert (np.abs(depth[valid] - metres[valid]) <= metres[valid] ** 2 / 10100.0 + 1e-4).all()


def test_mono16_is_millimetres_like_16uc1():
    format_text, data = encode_compressed_depth(np.array([[1500, 0]], np.uint16), "mono16")
    assert format_text == "mono16; compressedDepth png"
    depth, _ = decode_compressed_depth(message(format_text, data))
    np.testing.assert_allclose(depth, [[1.5, 0.0]])


def test_16uc1_beyond_depth_max_becomes_no_data_as_the_plugin_does():
    _, data = encode_compressed_depth(np.array([[9999, 10001]], np.uint16), depth_max=10.0)
    depth, _ = decode_compressed_depth(message("16UC1; compressedDepth png", data))
    np.testing.assert_allclose(depth, [[9.999, 0.0]], rtol=1e-6)


@pytest.mark.parametrize(("text", "expected"), [
    ("16UC1; compressedDepth png", ("16UC1", "png")),
    ("32FC1; compressedDepth png", ("32FC1", "png")),
    ("16UC1; compressedDepth", ("16UC1", "png")),  # a bare name means png
    ("16UC1", ("16UC1", "png")),  # the oldest publishers wrote no codec at all
    ("16UC1; compressedDepth rvl", ("16UC1", "rvl")),
    ("mono16; compressedDepth png", ("mono16", "png")),  # any 16-bit encoding, as codec.cpp
])
def test_format_strings_read_as_codec_cpp_reads_them(text, expected):
    parsed = parse_format(text)
    assert (parsed.encoding, parsed.codec) == expected


def test_compressed_depth_is_told_from_ordinary_compressed_images():
    assert is_compressed_depth("16UC1; compressedDepth png")
    assert not is_compressed_depth("rgb8; jpeg compressed bgr8")


@pytest.mark.parametrize(("text", "data", "reason"), [
    ("16UC1; compressedDepth rvl", b"\x00" * 40, "contains zero"),
    ("16UC1; compressedDepth rvl", b"\x00" * 12 + struct.pack("<II", 1000, 1000) + b"\x00" * 8,
     "more than its"),
    ("16UC1; compressedDepth rvl", b"\x00" * 12 + struct.pack("<II", 4, 2) + b"\x00" * 8,
     "ends after"),
    ("16UC1; compressedDepth zstd", b"\x00" * 40, "unsupported compressed depth format"),
    ("rgb8; compressedDepth png", b"\x00" * 40, "encoding 'rgb8'"),
    ("16UC1; compressedDepth png", b"\x00" * 12, "holds no image"),
    ("16UC1; compressedDepth png", b"\x00" * 12 + b"GIF89a....", "not a PNG"),
    ("16UC1; compressedDepth png", b"\x00" * 12 + b"\x89PNG\r\n\x1a\n" + b"\x00" * 20,
     "cannot be decoded"),
])
def test_frames_the_decoder_cannot_use_are_refused_by_name(text, data, reason):
    with pytest.raises(ValueError, match=reason):
        decode_compressed_depth(message(text, data))


def test_an_8_bit_png_is_not_depth():
    _, encoded = cv2.imencode(".png", np.zeros((3, 3), np.uint8))
    data = struct.pack("<iff", 0, 0.0, 0.0) + encoded.tobytes()
    with pytest.raises(ValueError, match="16-bit"):
        decode_compressed_depth(message("16UC1; compressedDepth png", data))


def test_32fc1_with_an_unknown_compression_format_is_refused():
    data = struct.pack("<iff", -1, 10100.0, -1009.0) + png16(np.ones((2, 2)))
    with pytest.raises(ValueError, match="INV_DEPTH"):
        decode_compressed_depth(message("32FC1; compressedDepth png", data))


def test_origin_points_are_no_data():
    points = np.array([[0, 0, 0], [0, 0, 1.5], [0.1, 0, 0], [0, 0, 0]], np.float32)
    np.testing.assert_array_equal(without_origin_points(points), points[1:3])
    assert without_origin_points(points[1:3]) is not None
    assert len(without_origin_points(np.zeros((0, 3), np.float32))) == 0


def test_rvl_stream_worked_out_by_hand_decodes():
    # Pixels 0 0 5 6: zeros 2 -> nibble 2; non-zeros 2 -> 2; delta +5 -> zigzag 10 -> nibbles
    # 0xA (low 3 bits 2, more) then 1; delta +1 -> zigzag 2 -> 2. Five nibbles from the high
    # end of one little-endian int32 word, zero padded: 0x22A12000.
    stream = struct.pack("<I", 0x22A12000)
    np.testing.assert_array_equal(decode_rvl(stream, 4), [0, 0, 5, 6])
    assert encode_rvl(np.array([[0, 0], [5, 6]]))[8:] == stream
    # A falling value: delta -6 -> zigzag 11 -> nibbles 0xB, 1.
    np.testing.assert_array_equal(
        decode_rvl(encode_rvl(np.array([[7, 1]]))[8:], 2), [7, 1])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_rvl_round_trips_runs_of_zeros_and_values_like_the_plugin_test(seed):
    rng = np.random.default_rng(seed)
    lengths = rng.integers(0, 10, size=2000)
    values = rng.integers(0, 10, size=2000) * rng.integers(1, 6000, size=2000)
    flat = np.repeat(values, lengths)[: 60 * 50].astype(np.uint16)
    image = np.pad(flat, (0, 60 * 50 - flat.size)).reshape(60, 50)
    image[0, :3] = (65535, 1, 65535)  # wrap-around deltas
    np.testing.assert_array_equal(decode_rvl_image(encode_rvl(image)), image)
    assert (decode_rvl_image(encode_rvl(np.zeros((3, 4), np.uint16))) == 0).all()


def test_rvl_compressed_depth_decodes_like_png_in_both_encodings():
    rng = np.random.default_rng(9)
    millimetres = rng.integers(300, 9000, size=(30, 40)).astype(np.uint16)
    millimetres[:10] = 0
    png = decode_compressed_depth(message(*encode_compressed_depth(millimetres)))[0]
    rvl_format, rvl_data = encode_compressed_depth(millimetres, codec="rvl")
    assert rvl_format == "16UC1; compressedDepth rvl"
    np.testing.assert_array_equal(decode_compressed_depth(message(rvl_format, rvl_data))[0], png)
    metres = np.where(millimetres > 0, millimetres / np.float32(1000), np.nan).astype(np.float32)
    png = decode_compressed_depth(message(*encode_compressed_depth(metres, "32FC1")))[0]
    rvl = decode_compressed_depth(message(*encode_compressed_depth(metres, "32FC1",
                                                                   codec="rvl")))[0]
    np.testing.assert_array_equal(np.isnan(rvl), np.isnan(png))
    np.testing.assert_allclose(rvl[~np.isnan(rvl)], png[~np.isnan(png)])
