"""`vineyard-nav replay BAG`: a recorded camera stream, live into the graph or offline.

Publish mode (default) republishes the camera topics at the recorded rate (publish); offline
mode runs the row fitter and the NMPC in-process on every frame and writes per-frame results,
a summary and plots (offline); --info lists the bag (bag_info) and --bench measures offline
speed (benchmarks.bench_replay). Unusable input of any kind ends with one line and exit 2.
"""

from __future__ import annotations

import argparse
import sys

from vineyard_nav.tools.bags.bag_io import InputError
from vineyard_nav.tools.benchmarks.bench_replay import bench_replay, format_bench
from vineyard_nav.tools.replay import PROGRAM
from vineyard_nav.tools.replay.bag_info import describe_bag
from vineyard_nav.tools.replay.offline import run_offline
from vineyard_nav.tools.replay.publish import PublishOptions, publish
from vineyard_nav.tools.replay.summary import format_summary


def main(arguments: argparse.Namespace) -> int:
    try:
        if arguments.bench:
            given = [arguments.bag] if arguments.bag is not None else []
            print(format_bench(bench_replay(quick=False, bags=given)))
            return 0
        if arguments.bag is None:
            raise InputError("give a bag (or --bench)")
        if arguments.info:
            print(describe_bag(arguments.bag))
            return 0
        if arguments.offline:
            run = run_offline(arguments.bag, arguments.topic, arguments.params,
                              arguments.output)
            print(format_summary(run))
            return 0
        options = PublishOptions(arguments.topic, arguments.rate, arguments.loop,
                                 arguments.restamp, getattr(arguments, "wait", 2.0))
        return publish(arguments.bag, options)
    except InputError as error:
        print(f"{PROGRAM}: {error}", file=sys.stderr)
        return 2
