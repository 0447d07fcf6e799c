"""`vineyard-nav report` (`make results`): re-run the benchmarks and evaluations and rewrite
docs/results.md.

The report is the list SECTIONS. Each section is one command: its name, its argv, and how
its table is taken from the command's stdout or from the JSON file it writes. The file holds
one block per section with the command, the date, the machine (cores, CPU model, load
average at the start, Python and ROS versions) and the table, and nothing else, so each
block is rewritten on its own: `--only NAME` re-runs that section and keeps the others.

Adding a section is one entry in SECTIONS, for example

    Section("bench_graph", "Node graph", ("vineyard-nav", "bench", "graph")),

with `quick=` the argv of a short form for `--quick` (a smoke test, not figures), and
`planned=True` while the command does not exist yet (the block then says so, and the
section runs only when named with --only).
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import re
import shlex
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

# An extractor gets the command's stdout and its output folder and returns markdown.
Extractor = Callable[[str, Path], str]

OUTPUT = "{output}"  # in an argv: the section's own folder under output/report


def tables_from_stdout(stdout: str, output: Path) -> str:
    """Every markdown table the command printed (consecutive lines starting with '|')."""
    tables, current = [], []
    for line in stdout.splitlines():
        if line.startswith("|"):
            current.append(line.rstrip())
        elif current:
            tables.append("\n".join(current))
            current = []
    if current:
        tables.append("\n".join(current))
    return "\n\n".join(tables)


def preformatted(stdout: str, output: Path) -> str:
    """A command that prints a plain-text table: its stdout as it is, in a code block
    (without the bench's own '== bench NAME ==' heading)."""
    lines = [line.rstrip() for line in stdout.splitlines() if not line.startswith("== ")]
    text = "\n".join(lines).strip("\n")
    return f"```\n{text}\n```" if text else ""


def json_table(filename: str, formatter: str) -> Extractor:
    """The table `formatter` ('module:function') makes of the JSON file the command wrote
    in its output folder."""
    def extract(stdout: str, output: Path) -> str:
        import importlib

        module, function = formatter.split(":")
        rows = json.loads((output / filename).read_text())
        return getattr(importlib.import_module(module), function)(rows).strip()
    return extract


@dataclass(frozen=True)
class Section:
    name: str
    title: str
    argv: tuple[str, ...]
    extract: Extractor = tables_from_stdout
    quick: tuple[str, ...] | None = None
    planned: bool = False


# The suite prints its table (ours with the baseline's row under each scenario) itself.
SUITE_TABLE = tables_from_stdout

SECTIONS: tuple[Section, ...] = (
    Section("bench_perception", "Perception: row fitting against the paper's literal order",
            ("vineyard-nav", "bench", "perception"), extract=preformatted,
            quick=("vineyard-nav", "bench", "perception", "--quick")),
    Section("bench_nmpc", "NMPC solve times against the naive set-up",
            ("vineyard-nav", "bench", "nmpc"),
            quick=("vineyard-nav", "bench", "nmpc", "--quick")),
    Section("bench_replay", "Offline bag replay", ("vineyard-nav", "bench", "replay"),
            extract=preformatted, quick=("vineyard-nav", "bench", "replay", "--quick")),
    Section("eval_lockstep", "Scenario suite, lock-step (the algorithms alone, no DDS)",
            ("vineyard-nav", "eval", "--lockstep", "--seeds", "1", "--output", OUTPUT),
            extract=SUITE_TABLE,
            quick=("vineyard-nav", "eval", "--lockstep", "--seeds", "1", "--scenarios",
                   "straight_1p5", "--output", OUTPUT)),
    Section("eval_dds", "Scenario suite over DDS (every node its own process)",
            ("vineyard-nav", "eval", "--seeds", "1", "--output", OUTPUT),
            extract=SUITE_TABLE),
    Section("eval_faults", "Fault injection", ("vineyard-nav", "eval", "faults", "--output",
                                               OUTPUT)),
    Section("demo", "Closed loop: the demo row over DDS",
            ("vineyard-nav", "demo", "--output", OUTPUT)),
    Section("eval_soak", "Soak: memory and command rate over ten minutes",
            ("vineyard-nav", "eval", "faults", "--soak", "10", "--output", OUTPUT)),
    Section("eval_randomised", "Randomised worlds against the naive baseline, lock-step",
            ("vineyard-nav", "eval", "--lockstep", "--randomised", "2", "--output", OUTPUT)),
    Section("eval_multi_row", "Multi-row missions with headland turns, lock-step",
            ("vineyard-nav", "eval", "--lockstep", "--seeds", "3", "--no-baseline",
             "--scenarios", "turn_left_2m", "turn_right_husky", "headland_skip",
             "curved_block", "serpentine_4", "--output", OUTPUT)),
    Section("eval_fast", "Scenario suite at 1.0 m/s beside 0.4 m/s in the same run, lock-step",
            ("vineyard-nav", "eval", "--lockstep", "--seeds", "1", "--speed", "1.0", "0.4",
             "--no-baseline", "--output", OUTPUT), extract=SUITE_TABLE),
    Section("eval_dds_fast", "Scenario suite at 1.0 m/s beside 0.4 m/s over DDS, three seeds",
            ("vineyard-nav", "eval", "--seeds", "3", "--speed", "1.0", "0.4", "--no-baseline",
             "--no-render-at-idle", "--output", OUTPUT), extract=SUITE_TABLE),
    Section("bench_graph", "Node graph CPU and latency", ("vineyard-nav", "bench", "graph"),
            extract=preformatted),
)

HEADER = """# Results

Every table here is rewritten by `vineyard-nav report` (`make results`); one section by
`vineyard-nav report --only NAME`. Do not edit by hand.
"""

BLOCK = re.compile(r"<!-- section: (?P<name>[\w-]+) -->\n.*?<!-- end section: (?P=name) -->\n",
                   re.S)


def shown(argv: Sequence[str]) -> str:
    """The command as a user types it (the report's own --output folder left out)."""
    parts = list(argv)
    if OUTPUT in parts and parts[parts.index(OUTPUT) - 1] == "--output":
        del parts[parts.index(OUTPUT) - 1:parts.index(OUTPUT) + 1]
    return shlex.join(parts)


def machine() -> str:
    """Cores, CPU model, load average now, Python and ROS versions, on one line."""
    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    load = " / ".join(f"{value:.2f}" for value in os.getloadavg())
    ros = os.environ.get("ROS_DISTRO", "")
    try:
        from importlib.metadata import version

        ros = f"{ros or 'jazzy'} (rclpy {version('rclpy')})"
    except Exception:  # no rclpy: say so rather than fail the report
        ros = ros or "not installed"
    return (f"{os.cpu_count()} cores, {model}; load average {load} (1 / 5 / 15 min) at the "
            f"start; Python {platform.python_version()}; ROS 2 {ros}")


def _argv(argv: Sequence[str], output: Path) -> list[str]:
    resolved = [str(output) if part == OUTPUT else part for part in argv]
    if resolved and resolved[0] == "vineyard-nav":
        return [sys.executable, "-m", "vineyard_nav.cli", *resolved[1:]]
    return resolved


def run_section(section: Section, quick: bool, output_root: Path,
                echo: bool = True) -> str:
    """Run a section's command and return its block."""
    argv = section.quick if quick and section.quick else section.argv
    output = output_root / section.name
    output.mkdir(parents=True, exist_ok=True)
    started = datetime.datetime.now(datetime.UTC)
    about = machine()
    clock = time.monotonic()
    process = subprocess.Popen(_argv(argv, output), stdout=subprocess.PIPE, text=True,
                               env={**os.environ, "PYTHONUNBUFFERED": "1"})
    lines = []
    assert process.stdout is not None
    for line in process.stdout:
        lines.append(line)
        if echo:
            print(line, end="", flush=True)
    code = process.wait()
    seconds = time.monotonic() - clock
    try:
        table = section.extract("".join(lines), output)
    except (OSError, ValueError, KeyError) as error:
        table = f"(no table: {error})"
    status = "" if code == 0 else f"; exit code {code}"
    return block(section, argv, [
        f"- run: {started:%Y-%m-%d %H:%M} UTC, {seconds:.0f} s{status}",
        f"- machine: {about}"], table or "(the command printed no table)")


def block(section: Section, argv: Sequence[str], facts: Sequence[str], body: str) -> str:
    body_lines = [body, ""] if body else []
    return "\n".join([f"<!-- section: {section.name} -->", f"## {section.title}", "",
                      f"`{shown(argv)}`", "", *facts, "", *body_lines,
                      f"<!-- end section: {section.name} -->", ""])


def pending(section: Section) -> str:
    why = "planned: the command is not there yet" if section.planned else "not run yet"
    return block(section, section.argv, [f"- {why}"], "")


def existing_blocks(path: Path) -> dict[str, str]:
    if not path.exists():
        return {}
    return {match.group("name"): match.group(0) for match in BLOCK.finditer(path.read_text())}


def write_report(path: Path, sections: Sequence[Section], only: Sequence[str] | None = None,
                 quick: bool = False, output_root: Path = Path("output/report"),
                 echo: bool = True) -> list[str]:
    """Rewrite the report at path; return the names of the sections that were run."""
    names = {section.name for section in sections}
    unknown = sorted(set(only or ()) - names)
    if unknown:
        raise ValueError(f"unknown section {', '.join(unknown)}; one of {', '.join(names)}")
    kept = existing_blocks(path)
    blocks, ran = [], []
    for section in sections:
        if only:
            chosen = section.name in only
        else:  # --quick runs only the sections that have a quick form
            chosen = not section.planned and (not quick or section.quick is not None)
        if chosen:
            if echo:
                print(f"== {section.name}: {shown(section.argv)} ==", flush=True)
            blocks.append(run_section(section, quick, output_root, echo))
            ran.append(section.name)
            # Written after every section, so an interrupted report keeps what it has.
            kept[section.name] = blocks[-1]
            _write(path, [kept.get(s.name) or pending(s) for s in sections])
        else:
            blocks.append(kept.get(section.name) or pending(section))
    _write(path, blocks)
    return ran


def _write(path: Path, blocks: Sequence[str]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(HEADER + "\n" + "\n".join(blocks))


def main(arguments) -> int:
    if arguments.list:
        for section in SECTIONS:
            print(f"{section.name:18} {shown(section.argv)}"
                  + ("  (planned)" if section.planned else ""))
        return 0
    try:
        ran = write_report(arguments.output, SECTIONS, arguments.only, arguments.quick)
    except ValueError as error:
        print(f"vineyard-nav report: {error}", file=sys.stderr)
        return 2
    print(f"wrote {arguments.output} ({', '.join(ran) or 'no section run'})")
    return 0
