"""RVL (run-length, variable-length) depth coding as compressed_depth_image_transport's
rvl_codec.cpp writes it, decoded in numpy.

The stream is little-endian int32 words filled with 4-bit nibbles from the high end. Each
value is a run of nibbles holding 3 bits each, least significant first, the 0x8 bit saying
"more follows". The values alternate: a count of zero pixels, a count of non-zero pixels,
then one zigzag-coded delta per non-zero pixel (each pixel is the previous non-zero pixel
plus its delta, modulo 2^16). The last word is padded with zero nibbles.

Decoding splits the nibbles into values in one vectorised pass, walks the runs in Python
(one step per run of zeros, not per pixel) and rebuilds the pixels with one cumulative sum.
"""

from __future__ import annotations

import numpy as np

_SIZE_BYTES = 8  # uint32 cols, uint32 rows ahead of the stream (codec.cpp)


def _values(stream: bytes | memoryview) -> np.ndarray:
    """Every VLE value in the stream, padding nibbles included (they read as zeros)."""
    usable = len(stream) - len(stream) % 4
    words = np.frombuffer(stream[:usable], dtype="<u4")
    shifts = np.arange(28, -4, -4, dtype=np.uint32)
    nibbles = ((words[:, None] >> shifts[None, :]) & 0xF).reshape(-1).astype(np.int64)
    if nibbles.size == 0:
        return nibbles
    last = (nibbles & 0x8) == 0
    if not last[-1]:  # a value cut off by the end of the data
        last[-1] = True
    group = np.concatenate(([0], np.cumsum(last[:-1])))
    starts = np.flatnonzero(np.concatenate(([True], last[:-1])))
    position = np.arange(nibbles.size) - starts[group]
    if position.max(initial=0) > 10:  # more than 32 bits in one value
        raise ValueError("RVL stream holds a value longer than 32 bits")
    return np.bincount(group, weights=(nibbles & 0x7) << (3 * position)).astype(np.int64)


def decode_rvl(stream: bytes | memoryview, pixels: int) -> np.ndarray:
    """(pixels,) uint16 from an RVL stream; ValueError when the stream runs out or overflows."""
    values = _values(stream)
    starts, lengths, offsets = [], [], []
    index = cursor = 0
    while index < pixels:
        if cursor + 2 > values.size:
            raise ValueError(f"RVL stream ends after {index} of {pixels} pixels")
        zeros, nonzeros = int(values[cursor]), int(values[cursor + 1])
        index += zeros
        cursor += 2
        if nonzeros:
            if index + nonzeros > pixels or cursor + nonzeros > values.size:
                raise ValueError(f"RVL run of {nonzeros} pixels at {index} overflows the "
                                 f"{pixels}-pixel image")
            starts.append(index)
            lengths.append(nonzeros)
            offsets.append(cursor)
        index += nonzeros
        cursor += nonzeros
    if index > pixels:
        raise ValueError(f"RVL runs cover {index} pixels, the image has {pixels}")
    output = np.zeros(pixels, dtype=np.uint16)
    if not lengths:
        return output
    lengths_array = np.asarray(lengths)
    within = np.arange(lengths_array.sum()) - np.repeat(np.cumsum(lengths_array) - lengths_array,
                                                        lengths_array)
    positive = values[np.repeat(offsets, lengths) + within]
    delta = (positive >> 1) ^ -(positive & 1)
    output[np.repeat(starts, lengths) + within] = (np.cumsum(delta) & 0xFFFF).astype(np.uint16)
    return output


def decode_rvl_image(payload: bytes | memoryview) -> np.ndarray:
    """The (rows, cols) uint16 image of codec.cpp's RVL payload: cols, rows, then the stream,
    with its sanity check (RVL compresses at most about 4:1 on 2-byte pixels)."""
    if len(payload) < _SIZE_BYTES:
        raise ValueError(f"RVL payload of {len(payload)} bytes has no image size")
    cols, rows = np.frombuffer(payload[:_SIZE_BYTES], dtype="<u4")
    pixels = int(cols) * int(rows)
    if pixels == 0:
        raise ValueError(f"RVL image size {cols}x{rows} contains zero")
    if pixels > len(payload) * 5:
        raise ValueError(f"RVL image reports size {cols}x{rows}, more than its "
                         f"{len(payload)} bytes can hold")
    return decode_rvl(payload[_SIZE_BYTES:], pixels).reshape(int(rows), int(cols))


def encode_rvl(image: np.ndarray) -> bytes:
    """rvl_codec.cpp's CompressRVL, with codec.cpp's cols/rows ahead (for tests and
    recording; a plain loop, which is fast enough for the images they use)."""
    image = np.asarray(image, dtype=np.uint16)
    rows, cols = image.shape
    flat = image.reshape(-1).tolist()
    nibbles: list[int] = []

    def put(value: int) -> None:
        while True:
            nibble = value & 0x7
            value >>= 3
            nibbles.append(nibble | 0x8 if value else nibble)
            if not value:
                return

    index, previous, end = 0, 0, len(flat)
    while index < end:
        zeros = index
        while index < end and flat[index] == 0:
            index += 1
        put(index - zeros)
        run = index
        while run < end and flat[run] != 0:
            run += 1
        put(run - index)
        for current in flat[index:run]:
            delta = current - previous
            put((delta << 1) ^ (delta >> 31))
            previous = current
        index = run
    nibbles += [0] * (-len(nibbles) % 8)
    packed = np.asarray(nibbles, dtype=np.uint32).reshape(-1, 8)
    words = (packed << np.arange(28, -4, -4, dtype=np.uint32)).sum(axis=1, dtype=np.uint32)
    return np.array([cols, rows], dtype="<u4").tobytes() + words.astype("<u4").tobytes()
