"""`vineyard-nav params`: every node's parameters, from the one schema (each node's SPECS).

  vineyard-nav params                          plain listing, every node
  vineyard-nav params --node supervisor        one node
  vineyard-nav params --markdown               tables grouped per node, shared parameters once
  vineyard-nav params --markdown --summary     the README's table: the main parameters
  vineyard-nav params --check README.md        exit 1 when a generated section is stale
  vineyard-nav params --write README.md        rewrite the generated sections in place

A generated section in a markdown file sits between two HTML comments; the opening one names
the options that produce it, so --check and --write regenerate it exactly:

  <!-- begin generated: vineyard-nav params --markdown --summary -->
  ...
  <!-- end generated: vineyard-nav params -->
"""

from __future__ import annotations

import importlib
import re
import shlex
from collections.abc import Iterable, Sequence
from dataclasses import replace
from pathlib import Path

from vineyard_nav.parameters import ParameterSpec

NODES = ("row_detector", "nmpc_controller", "fallback_controller", "target_detector",
         "target_approach", "supervisor")

# The README's table: what a user sets first on a new rover or row. The rest are in
# docs/parameters.md (`vineyard-nav params --markdown`) and `ros2 param describe`.
SUMMARY = (
    "max_linear_speed", "max_angular_speed", "safety_margin", "lane_mode", "odom_topic",
    "camera_x", "camera_z", "camera_frame", "cloud_topic", "input", "voxel_size", "z_min",
    "z_max", "min_point_fraction", "max_line_angle_deg", "traversable_vegetation", "horizon",
    "travel_weight", "angular_change_weight", "solver", "max_wall_time", "footprint_circles",
    "mission", "autostart", "cmd_vel_topic", "exit_distance", "stand_off",
)

BEGIN = re.compile(r"<!-- begin generated: vineyard-nav params (?P<options>[^>]*?) -->\n")
END = "<!-- end generated: vineyard-nav params -->"


def node_specs(node: str) -> tuple[ParameterSpec, ...]:
    """A node's declared parameters (its module's SPECS)."""
    if node not in NODES:
        raise ValueError(f"unknown node '{node}'; one of {', '.join(NODES)}")
    return importlib.import_module(f"vineyard_nav.nodes.{node}").SPECS


def _value(value: object) -> str:
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return format(value, ".6g")
    return repr(value)


def _range(spec: ParameterSpec) -> str:
    if spec.choices:
        return ", ".join(spec.choices)
    if spec.minimum is None and spec.maximum is None:
        return ""
    low = "" if spec.minimum is None else _value(spec.minimum)
    high = "" if spec.maximum is None else _value(spec.maximum)
    return f"{low} .. {high}"


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def _key(spec: ParameterSpec) -> str:
    """Two nodes share a parameter when they declare it the same way."""
    return repr((spec.name, spec.default, spec.description, spec.minimum, spec.maximum,
                 spec.choices))


def _grouped(nodes: Sequence[str]) -> tuple[list[tuple[ParameterSpec, list[str]]],
                                              dict[str, list[ParameterSpec]]]:
    """Parameters declared identically by two or more of the nodes (with the nodes), and
    each node's own parameters, in declaration order."""
    users: dict[str, tuple[ParameterSpec, list[str]]] = {}
    for node in nodes:
        for spec in node_specs(node):
            users.setdefault(_key(spec), (spec, []))[1].append(node)
    shared = [(spec, names) for spec, names in users.values() if len(names) > 1]
    shared_keys = {_key(spec) for spec, _ in shared}
    own = {node: [spec for spec in node_specs(node) if _key(spec) not in shared_keys]
           for node in nodes}
    return shared, own


def _first_sentence(spec: ParameterSpec) -> ParameterSpec:
    """The spec with only the first sentence of its description (the summary table's)."""
    sentence = re.split(r"(?<=\.)\s", spec.description, maxsplit=1)[0]
    return replace(spec, description=sentence)


def _table(rows: Iterable[tuple[ParameterSpec, list[str] | None]], with_nodes: bool) -> str:
    header = "| parameter | default | range | " + ("nodes | " if with_nodes else "") + \
        "description |"
    lines = [header, "|---|---|---|" + ("---|" if with_nodes else "") + "---|"]
    for spec, names in rows:
        cells = [f"`{spec.name}`", f"`{_value(spec.default)}`", _cell(_range(spec))]
        if with_nodes:
            cells.append("all" if set(names or ()) == set(NODES) else ", ".join(names or ()))
        cells.append(_cell(spec.description))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def markdown(nodes: Sequence[str] = NODES, summary: bool = False) -> str:
    """Markdown tables: shared parameters once with the nodes that declare them, then one
    table per node. With summary, one table of the SUMMARY parameters."""
    shared, own = _grouped(nodes)
    if summary:
        rows: dict[str, tuple[ParameterSpec, list[str]]] = {}
        for spec, names in shared:
            rows.setdefault(spec.name, (spec, names))
        for node in nodes:
            for spec in own[node]:
                if spec.name in rows:
                    rows[spec.name][1].append(node)
                else:
                    rows[spec.name] = (spec, [node])
        chosen = [(_first_sentence(spec), sorted(names, key=NODES.index))
                  for spec, names in (rows[name] for name in SUMMARY if name in rows)]
        return _table(chosen, with_nodes=True) + "\n"
    parts = []
    if shared:
        parts += ["### Shared by several nodes", "", _table(shared, with_nodes=True), ""]
    for node in nodes:
        if own[node]:
            parts += [f"### {node}", "", _table(((spec, None) for spec in own[node]),
                                                   with_nodes=False), ""]
    return "\n".join(parts)


def plain(nodes: Sequence[str] = NODES) -> str:
    lines = []
    for node in nodes:
        lines.append(f"{node}:")
        for spec in node_specs(node):
            bounds = _range(spec)
            lines.append(f"  {spec.name} = {_value(spec.default)}"
                         + (f"  [{bounds}]" if bounds else ""))
            lines.append(f"      {spec.description}")
    return "\n".join(lines) + "\n"


def _options(text: str):
    import argparse

    parser = argparse.ArgumentParser(add_help=False)
    parser.add_argument("--markdown", action="store_true")
    parser.add_argument("--summary", action="store_true")
    parser.add_argument("--node", action="append", default=None)
    return parser.parse_args(shlex.split(text))


def render(markdown_output: bool, summary: bool, nodes: Sequence[str] | None) -> str:
    chosen = tuple(nodes) if nodes else NODES
    if markdown_output or summary:
        return markdown(chosen, summary=summary)
    return plain(chosen)


def regenerate(text: str) -> str:
    """The text with every generated section rewritten from the schema."""
    out, position = [], 0
    for match in BEGIN.finditer(text):
        end = text.find(END, match.end())
        if end < 0:
            raise ValueError(f"'{match.group(0).strip()}' has no '{END}'")
        options = _options(match.group("options"))
        out += [text[position:match.end()],
                render(options.markdown, options.summary, options.node)]
        position = end
    out.append(text[position:])
    return "".join(out)


def check(paths: Iterable[Path]) -> list[Path]:
    """The files whose generated sections differ from the schema (or that have none)."""
    stale = []
    for path in paths:
        text = path.read_text()
        if not BEGIN.search(text) or regenerate(text) != text:
            stale.append(path)
    return stale


def main(arguments) -> int:
    if arguments.check or arguments.write:
        for path in arguments.write or ():
            path.write_text(regenerate(path.read_text()))
            print(f"rewrote the generated parameter sections of {path}")
        stale = check(arguments.check or ())
        for path in stale:
            print(f"{path}: the parameter tables are stale; run "
                  f"`vineyard-nav params --write {path}`")
        return 1 if stale else 0
    try:
        print(render(arguments.markdown, arguments.summary, arguments.node), end="")
    except ValueError as error:
        print(f"vineyard-nav params: {error}")
        return 2
    return 0
