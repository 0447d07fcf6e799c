"""`vineyard-nav`: one command for the jobs around the nodes.

  vineyard-nav demo                 closed loop: simulator + the whole node graph
  vineyard-nav bringup              the node graph against live topics (rover or simulator)
  vineyard-nav bench perception     row-fitting speed vs the paper's literal order
  vineyard-nav bench nmpc           NMPC solve times vs the naive do-mpc-style set-up
  vineyard-nav bench replay         offline bag replay frames per second
  vineyard-nav bench graph          848x480 30 Hz cloud and depth through the live node graph
  vineyard-nav eval                 scenario suite over seeds, Table I style
  vineyard-nav eval faults          fault injection table (and --soak MINUTES)
  vineyard-nav replay BAG           replay a recorded bag, live or offline
  vineyard-nav params               every node's parameters (--markdown for the tables)
  vineyard-nav report               re-run the benchmarks and evaluations: docs/results.md
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from vineyard_nav.tools.stop_signals import stop_on_interrupt_and_terminate


def _bringup(arguments: argparse.Namespace) -> int:
    from vineyard_nav.bringup_plan import BringupArguments, plan
    from vineyard_nav.tools.bringup import run

    try:
        graph = plan(BringupArguments(
            robot=arguments.robot, namespace=arguments.namespace,
            params_files=tuple(Path(p) for p in arguments.params_file),
            use_sim_time=arguments.use_sim_time, log_level=arguments.log_level,
            autostart=arguments.autostart, use_respawn=arguments.use_respawn))
    except (FileNotFoundError, ValueError) as error:
        print(f"vineyard-nav bringup: {error}", file=sys.stderr)
        return 2
    return run(graph)


def _flag(text: str) -> bool:
    from vineyard_nav.bringup_plan import parse_flag

    try:
        return parse_flag(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from error


def _add_bringup_arguments(bringup: argparse.ArgumentParser) -> None:
    """The launch file's arguments, same names and meanings (vineyard_nav.bringup_plan)."""
    from vineyard_nav.bringup_plan import LOG_LEVELS, ROBOTS

    bringup.add_argument("--robot", default="jackal", choices=ROBOTS,
                         help="config/<robot>.yaml, the base of every node's parameters")
    bringup.add_argument("--namespace", default="",
                         help="robot namespace, e.g. j100_0000; default: system.namespace of "
                              "/etc/clearpath/robot.yaml when present, else none; '/' for none")
    bringup.add_argument("--params-file", "--params", dest="params_file", action="append",
                         default=[], metavar="FILE",
                         help="parameters YAML layered over the robot config (repeatable, "
                              "later files win)")
    bringup.add_argument("--use-sim-time", type=_flag, nargs="?", const=True, default=False,
                         metavar="BOOL")
    bringup.add_argument("--log-level", default="info", choices=LOG_LEVELS)
    bringup.add_argument("--autostart", type=_flag, nargs="?", const=True, default=None,
                         metavar="BOOL", help="start the mission at once; default: the "
                                              "config's supervisor autostart")
    bringup.add_argument("--use-respawn", type=_flag, nargs="?", const=True, default=False,
                         metavar="BOOL", help="restart a node that dies (default off: a "
                                              "crashed controller must not drive again)")
    bringup.add_argument("--no-respawn", dest="use_respawn", action="store_false",
                         help=argparse.SUPPRESS)


def _bench(arguments: argparse.Namespace) -> int:
    from vineyard_nav.tools.benchmarks.command import main

    return main(arguments.what, as_json=arguments.json, quick=arguments.quick)


def _demo(arguments: argparse.Namespace) -> int:
    from vineyard_nav.tools.demo import main

    return main(arguments)


def _eval(arguments: argparse.Namespace) -> int:
    from vineyard_nav.tools.evaluation.evaluate import main

    return main(arguments)


def _replay(arguments: argparse.Namespace) -> int:
    from vineyard_nav.tools.replay.command import main

    return main(arguments)


def _params(arguments: argparse.Namespace) -> int:
    from vineyard_nav.tools.params import main

    return main(arguments)


def _report(arguments: argparse.Namespace) -> int:
    from vineyard_nav.tools.report import main

    return main(arguments)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="vineyard-nav", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    commands = parser.add_subparsers(dest="command", required=True)

    demo = commands.add_parser("demo", help="closed-loop run in the built-in simulator")
    demo.add_argument("--scenario", default="straight_1p5")
    demo.add_argument("--seed", type=int, default=0)
    demo.add_argument("--output", type=Path, default=Path("output/demo"))
    demo.add_argument("--timeout", type=float, default=None,
                      help="wall-clock limit [s]; default 150 for each row of the mission")
    demo.add_argument("--lockstep", action="store_true",
                      help="the same core in simulated time, without DDS (multi-row "
                           "missions on a loaded machine)")
    demo.set_defaults(handler=_demo)

    bringup = commands.add_parser("bringup", help="start the node graph")
    _add_bringup_arguments(bringup)
    bringup.set_defaults(handler=_bringup)

    bench = commands.add_parser("bench", help="benchmarks with a same-run baseline")
    bench.add_argument("what", choices=("perception", "nmpc", "replay", "graph", "all"))
    bench.add_argument("--json", action="store_true")
    bench.add_argument("--quick", action="store_true", help="fewer repeats")
    bench.set_defaults(handler=_bench)

    evaluate = commands.add_parser("eval", help="scenario suite or fault table")
    evaluate.add_argument("suite", nargs="?", default="suite", choices=("suite", "faults"))
    evaluate.add_argument("--seeds", type=int, default=3)
    evaluate.add_argument("--scenarios", nargs="*", default=None)
    evaluate.add_argument("--output", type=Path, default=Path("output/eval"))
    evaluate.add_argument("--soak", type=float, default=0.0, metavar="MINUTES")
    evaluate.add_argument("--lockstep", action="store_true",
                          help="run the suite in simulated time through the same core, "
                               "without DDS (deterministic; what the algorithms alone do)")
    evaluate.add_argument("--baseline", action=argparse.BooleanOptionalAction, default=True,
                          help="also run the naive baseline on every world and seed, and "
                               "compare (default on)")
    evaluate.add_argument("--randomised", type=int, default=0, metavar="N",
                          help="N drawn worlds per family (seeds 0..N-1), both controllers")
    evaluate.add_argument("--families", nargs="*", default=None,
                          help="families for --randomised (default: all)")
    evaluate.add_argument("--max-row-length", type=float, default=None, metavar="M",
                          help="cut rows, drawn or the scenarios', to this length [m]")
    evaluate.add_argument("--render-at-idle", action=argparse.BooleanOptionalAction,
                          default=True,
                          help="render the live loop's camera at SCHED_IDLE, on CPU no node "
                               "wants, as a real camera costs the host nothing (default); "
                               "--no-render-at-idle renders at the simulator's niceness 10, "
                               "for a machine whose niced batch jobs starve an idle renderer "
                               "(each run's metrics.json has the camera_rate it got)")
    evaluate.add_argument("--speed", type=float, nargs="+", default=None, metavar="V_MAX",
                          help="v_max [m/s] with the horizon, guard range and row-end coast "
                               "it implies (config/jackal_fast.yaml at 1.0); several (--speed "
                               "1.0 0.4) run each world and seed at each speed and print one "
                               "table; default: the config's 0.4")
    evaluate.set_defaults(handler=_eval)

    replay = commands.add_parser("replay", help="replay a recorded bag")
    replay.add_argument("bag", type=Path, nargs="?", default=None,
                        help="bag directory (or a .mcap / .db3 inside it)")
    replay.add_argument("--topic", default=None)
    replay.add_argument("--info", action="store_true", help="list the bag's topics and exit")
    replay.add_argument("--offline", action="store_true",
                        help="run the core in-process as fast as possible")
    replay.add_argument("--rate", type=float, default=1.0)
    replay.add_argument("--loop", action="store_true")
    replay.add_argument("--restamp", action="store_true")
    replay.add_argument("--params", type=Path, default=None)
    replay.add_argument("--output", type=Path, default=Path("output/replay"))
    replay.add_argument("--bench", action="store_true",
                        help="offline frames per second at 424x240 and 848x480")
    replay.add_argument("--wait", type=float, default=2.0,
                        help="wait up to this long [s] for a subscriber before playing")
    replay.set_defaults(handler=_replay)

    params = commands.add_parser("params", help="every node's parameters, from the schema")
    params.add_argument("--markdown", action="store_true",
                        help="markdown tables, shared parameters once")
    params.add_argument("--summary", action="store_true",
                        help="one markdown table of the main parameters (the README's)")
    params.add_argument("--node", action="append", default=None, metavar="NAME",
                        help="only this node (repeatable)")
    params.add_argument("--check", nargs="+", type=Path, default=None, metavar="FILE",
                        help="exit 1 when a file's generated parameter sections are stale")
    params.add_argument("--write", nargs="+", type=Path, default=None, metavar="FILE",
                        help="rewrite a file's generated parameter sections")
    params.set_defaults(handler=_params)

    report = commands.add_parser("report", help="re-run the benchmarks and evaluations "
                                                "and rewrite docs/results.md")
    report.add_argument("--output", type=Path, default=Path("docs/results.md"))
    report.add_argument("--only", nargs="+", default=None, metavar="NAME",
                        help="re-run these sections, keep the others from the file")
    report.add_argument("--quick", action="store_true",
                        help="each command's quick form (a smoke test, not figures)")
    report.add_argument("--list", action="store_true", help="list the sections and exit")
    report.set_defaults(handler=_report)
    return parser


def main(argv: list[str] | None = None) -> int:
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    arguments = build_parser().parse_args(argv)
    try:
        # Every command: Ctrl-C even when started as a background job, and SIGTERM runs the
        # finally blocks that stop node processes (see stop_signals).
        with stop_on_interrupt_and_terminate():
            return int(arguments.handler(arguments) or 0)
    except FileNotFoundError as error:
        print(f"vineyard-nav {arguments.command}: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # Ctrl-C or SIGTERM
        print(f"vineyard-nav {arguments.command}: stopped", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
