"""`vineyard-nav replay BAG --info`: the bag's topics with counts and rates, the camera stream
replay would use, and its mount as camera_* parameters when /tf_static gives it."""

from __future__ import annotations

from pathlib import Path

from vineyard_nav.core.transforms import is_optical_frame
from vineyard_nav.tools.bags.bag_io import (
    InputError,
    chain_to_base,
    find_camera_source,
    open_bag,
    resolve_bag,
    static_transforms,
    storage_of,
    topic_summaries,
)
from vineyard_nav.tools.replay.extrinsics import mount_parameters


def describe_bag(bag: Path) -> str:
    directory = resolve_bag(bag)
    with open_bag(bag) as reader:
        summaries = topic_summaries(reader)
        size = sum(item.stat().st_size for item in directory.iterdir() if item.is_file())
        count = reader.message_count
        duration = reader.duration * 1e-9 if count else 0.0
        lines = [f"bag: {directory} ({storage_of(directory)}, {size / 1e6:.2f} MB)",
                 f"messages: {count}, duration {duration:.3f} s"]
        width = max([len(s.name) for s in summaries] + [5])
        type_width = max([len(s.msgtype) for s in summaries] + [4])
        lines.append(f"{'topic':<{width}}  {'type':<{type_width}}  {'count':>6}  rate")
        for item in summaries:
            rate = (item.count - 1) / duration if duration > 0 and item.count > 1 else 0.0
            lines.append(f"{item.name:<{width}}  {item.msgtype:<{type_width}}  "
                         f"{item.count:>6}  {rate:.1f} Hz")
        if count == 0:
            raise InputError(f"the bag {bag} is empty (no messages)")
        try:
            source = find_camera_source(reader)
            lines.append(f"camera: {source.describe()}")
            matrix = chain_to_base(static_transforms(reader), "base_link", source.frame_id)
            if matrix is not None:
                mount = mount_parameters(matrix, is_optical_frame(source.frame_id))
                lines.append("extrinsics from /tf_static: " + ", ".join(
                    f"{k}={v:g}" for k, v in mount.items()))
            else:
                lines.append("extrinsics: no /tf_static chain to base_link; give --params")
        except InputError as error:
            lines.append(f"camera: none usable ({error})")
    return "\n".join(lines)
