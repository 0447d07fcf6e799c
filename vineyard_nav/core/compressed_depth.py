"""compressed_depth_image_transport's wire format, decoded and encoded without the plugin.

Field bags mostly hold the depth stream as image_transport's `compressedDepth` variant: a
sensor_msgs/CompressedImage whose `format` reads "<encoding>; compressedDepth <codec>" and
whose data is a 12-byte ConfigHeader followed by the compressed 16-bit image. The layout
follows the plugin's codec.cpp and compression_common.h:

    int32   format           compressionFormat: INV_DEPTH = 0 (UNDEFINED = -1)
    float32 depthParam[2]    depthQuantA, depthQuantB (meaningful for 32FC1 only)
    ...     PNG of a 16UC1 image, or for rvl: uint32 cols, uint32 rows, the RVL stream

For 16UC1 the PNG holds the millimetres as they are (the plugin leaves the quantisation
parameters unset, so they are ignored here). For 32FC1 it holds quantised inverse depth,
v = A / depth + B with A = z0 (z0 + 1) and B = 1 - A / depth_max, so depth = A / (v - B)
and v = 0 means no data. RVL streams are decoded by core.rvl.

The format string and the header are read from plain attributes (`format`, `data`), so the
decoder takes rclpy messages, rosbags messages and test doubles alike.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from vineyard_nav.core.rvl import decode_rvl_image, encode_rvl

# compression_common.h: enum compressionFormat { UNDEFINED = -1, INV_DEPTH };
INV_DEPTH = 0
UNDEFINED = -1
HEADER = struct.Struct("<iff")  # ConfigHeader: the enum (int32), then two float32
HEADER_BYTES = HEADER.size  # 12
# The publisher's defaults (compressed_depth_publisher.cpp): depth_max 10 m,
# depth_quantization 100, png_level 3.
DEPTH_MAX = 10.0
DEPTH_QUANTIZATION = 100.0
PNG_LEVEL = 3
# codec.cpp goes by bit depth: any single-channel 16-bit encoding is millimetres.
MILLIMETRE_ENCODINGS = ("16UC1", "mono16")
ENCODINGS = (*MILLIMETRE_ENCODINGS, "32FC1")
CODECS = ("png", "rvl")
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@dataclass(frozen=True, slots=True)
class DepthFormat:
    """What the `format` string says: the depth image's encoding and the codec inside."""

    encoding: str  # 16UC1 (or mono16) or 32FC1
    codec: str  # png or rvl

    def text(self) -> str:
        return f"{self.encoding}; compressedDepth {self.codec}"


def is_compressed_depth(format_text: str) -> bool:
    """Whether a CompressedImage `format` names the compressedDepth transport."""
    return "compressedDepth" in str(format_text)


def parse_format(format_text: str) -> DepthFormat:
    """The encoding and codec of a compressedDepth `format`, read as codec.cpp reads it:
    no ';' (the oldest publishers) and a bare "compressedDepth" both mean png."""
    text = str(format_text)
    encoding, separator, rest = text.partition(";")
    encoding = encoding.strip()
    if not separator or "compressedDepth png" in rest:
        codec = "png"
    elif "compressedDepth rvl" in rest:
        codec = "rvl"
    elif "compressedDepth" in rest and "compressedDepth " not in rest:
        codec = "png"
    else:
        raise ValueError(f"unsupported compressed depth format '{text}'")
    if encoding not in ENCODINGS:
        raise ValueError(f"compressed depth format '{text}' has encoding '{encoding}', "
                         f"not one of {', '.join(ENCODINGS)}")
    return DepthFormat(encoding, codec)


def read_header(data: bytes | memoryview) -> tuple[int, float, float]:
    """(compression format, depthQuantA, depthQuantB) from the first 12 bytes."""
    if len(data) <= HEADER_BYTES:
        raise ValueError(f"compressed depth data of {len(data)} bytes holds no image after "
                         f"its {HEADER_BYTES}-byte header")
    return HEADER.unpack_from(data, 0)


def _decode_png(payload: memoryview) -> np.ndarray:
    if bytes(payload[:8]) != _PNG_SIGNATURE:
        raise ValueError("compressed depth payload is not a PNG")
    image = cv2.imdecode(np.frombuffer(payload, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise ValueError("compressed depth PNG cannot be decoded")
    if image.dtype != np.uint16 or image.ndim != 2:
        raise ValueError(f"compressed depth PNG is {image.dtype} with shape {image.shape}, "
                         f"not a single-channel 16-bit image")
    return image


def decode_compressed_depth(message: Any) -> tuple[np.ndarray, DepthFormat]:
    """A compressedDepth CompressedImage as float32 metres (NaN or 0 where there is no data:
    NaN for 32FC1, 0 for 16UC1, as the plugin's decoded Image has them) and its format.

    Raises ValueError naming the problem for anything the plugin itself would not decode.
    """
    depth_format = parse_format(message.format)
    data = memoryview(message.data).cast("B") if len(message.data) else memoryview(b"")
    compression, quant_a, quant_b = read_header(data)
    payload = data[HEADER_BYTES:]
    raw = _decode_png(payload) if depth_format.codec == "png" else decode_rvl_image(payload)
    if depth_format.encoding in MILLIMETRE_ENCODINGS:
        return raw.astype(np.float32) * np.float32(0.001), depth_format
    if compression != INV_DEPTH:
        raise ValueError(f"32FC1 compressed depth has compression format {compression}, "
                         f"not INV_DEPTH ({INV_DEPTH})")
    if not (np.isfinite(quant_a) and np.isfinite(quant_b)) or quant_a <= 0.0:
        raise ValueError(f"invalid inverse-depth quantisation A={quant_a} B={quant_b}")
    return inverse_depth_metres(raw, quant_a, quant_b), depth_format


def inverse_depth_metres(quantised: np.ndarray, quant_a: float, quant_b: float) -> np.ndarray:
    """codec.cpp's 32FC1 decoding: depth = A / (v - B) in float32, v = 0 giving NaN."""
    values = quantised.astype(np.float32)
    with np.errstate(divide="ignore", invalid="ignore"):
        depth = np.float32(quant_a) / (values - np.float32(quant_b))
    depth[quantised == 0] = np.nan
    return depth


def quantisation(depth_max: float = DEPTH_MAX,
                 depth_quantization: float = DEPTH_QUANTIZATION) -> tuple[float, float]:
    """The publisher's (A, B): A = z0 (z0 + 1), B = 1 - A / depth_max, in float32."""
    quant_a = np.float32(depth_quantization) * (np.float32(depth_quantization) + np.float32(1))
    quant_b = np.float32(1) - quant_a / np.float32(depth_max)
    return float(quant_a), float(quant_b)


def encode_compressed_depth(depth: np.ndarray, encoding: str = "16UC1",
                            depth_max: float = DEPTH_MAX,
                            depth_quantization: float = DEPTH_QUANTIZATION,
                            png_level: int = PNG_LEVEL, codec: str = "png") -> tuple[str, bytes]:
    """(format, data) as the plugin's publisher makes them from a depth image.

    16UC1 takes uint16 millimetres, and values beyond depth_max become 0 as the plugin does;
    32FC1 takes float32 metres, and non-finite, non-positive or too far values become 0.
    """
    if encoding in MILLIMETRE_ENCODINGS:
        millimetres = np.array(depth, dtype=np.uint16, copy=True)
        millimetres[millimetres > np.uint16(int(depth_max * 1000.0))] = 0
        image, quant_a, quant_b = millimetres, 0.0, 0.0
    elif encoding == "32FC1":
        metres = np.asarray(depth, dtype=np.float32)
        quant_a, quant_b = quantisation(depth_max, depth_quantization)
        valid = np.isfinite(metres) & (metres > 0.0) & (metres < np.float32(depth_max))
        image = np.zeros(metres.shape, dtype=np.uint16)
        with np.errstate(divide="ignore", invalid="ignore"):
            values = np.float32(quant_a) / metres[valid] + np.float32(quant_b)
        # C++ converts float to unsigned short by truncation.
        image[valid] = np.clip(values, 0, 65535).astype(np.uint16)
    else:
        raise ValueError(f"compressed depth encodes {', '.join(ENCODINGS)}, got '{encoding}'")
    if image.ndim != 2 or image.size == 0:
        raise ValueError(f"depth image must be a non-empty 2-D array, got shape {image.shape}")
    header = HEADER.pack(INV_DEPTH, quant_a, quant_b)
    if codec == "rvl":
        return DepthFormat(encoding, "rvl").text(), header + encode_rvl(image)
    if codec != "png":
        raise ValueError(f"compressed depth codec must be png or rvl, got '{codec}'")
    ok, png = cv2.imencode(".png", image, [cv2.IMWRITE_PNG_COMPRESSION, int(png_level)])
    if not ok:
        raise ValueError("PNG encoding of the depth image failed")
    return DepthFormat(encoding, "png").text(), header + png.tobytes()
