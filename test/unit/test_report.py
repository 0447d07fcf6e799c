"""`vineyard-nav report`: the file layout, and --only keeping the other sections."""

from __future__ import annotations

import sys

from vineyard_nav.tools.report import (
    OUTPUT,
    SECTIONS,
    Section,
    existing_blocks,
    json_table,
    write_report,
)


def _stand_ins(first: str, second: str) -> tuple[Section, ...]:
    table = "| a | b |\\n|---|---|\\n| {} | 2 |"
    return (
        Section("first", "First", (sys.executable, "-c", f"print('noise'); print('{table}')"
                                   .format(first))),
        Section("second", "Second", (sys.executable, "-c", f"print('{table}')".format(second))),
        Section("later", "Later", ("vineyard-nav", "bench", "graph"), planned=True),
    )


def test_report_layout(tmp_path):
    path = tmp_path / "results.md"
    ran = write_report(path, _stand_ins("1", "1"), output_root=tmp_path / "out", echo=False)
    assert ran == ["first", "second"]
    text = path.read_text()
    assert text.startswith("# Results\n")
    blocks = existing_blocks(path)
    assert list(blocks) == ["first", "second", "later"]
    first = blocks["first"]
    assert "## First" in first and "- run: " in first and " UTC, " in first
    assert "- machine: " in first and "cores" in first and "Python" in first
    assert "load average" in first
    assert "| a | b |\n|---|---|\n| 1 | 2 |" in first
    assert "\nnoise\n" not in first  # only the table
    assert "planned" in blocks["later"] and "`vineyard-nav bench graph`" in blocks["later"]


def test_only_keeps_other_sections(tmp_path):
    path = tmp_path / "results.md"
    write_report(path, _stand_ins("1", "1"), output_root=tmp_path / "out", echo=False)
    before = existing_blocks(path)
    ran = write_report(path, _stand_ins("7", "7"), only=["second"],
                       output_root=tmp_path / "out", echo=False)
    assert ran == ["second"]
    after = existing_blocks(path)
    assert after["first"] == before["first"]
    assert "| 7 | 2 |" in after["second"] and "| 1 | 2 |" not in after["second"]
    assert list(after) == ["first", "second", "later"]


def test_a_failing_command_is_reported(tmp_path):
    path = tmp_path / "results.md"
    sections = (Section("broken", "Broken", (sys.executable, "-c", "raise SystemExit(3)")),)
    write_report(path, sections, output_root=tmp_path / "out", echo=False)
    assert "exit code 3" in existing_blocks(path)["broken"]


def test_every_section_has_a_unique_name_and_a_vineyard_nav_command():
    names = [section.name for section in SECTIONS]
    assert len(names) == len(set(names))
    assert all(section.argv[0] == "vineyard-nav" for section in SECTIONS)


def test_a_table_from_the_json_file_the_command_writes(tmp_path):
    path = tmp_path / "results.md"
    write = "import json, sys; open(sys.argv[1] + '/rows.json', 'w').write(json.dumps([1, 2]))"
    sections = (Section("from_json", "From JSON", (sys.executable, "-c", write, OUTPUT),
                        extract=json_table("rows.json", "json:dumps")),)
    write_report(path, sections, output_root=tmp_path / "out", echo=False)
    block = existing_blocks(path)["from_json"]
    assert "\n[1, 2]\n" in block


def test_quick_runs_only_sections_with_a_quick_form(tmp_path):
    path = tmp_path / "results.md"
    sections = (
        Section("slow", "Slow", (sys.executable, "-c", "print('| slow |')")),
        Section("fast", "Fast", (sys.executable, "-c", "print('| full |')"),
                quick=(sys.executable, "-c", "print('| quick |')")),
    )
    assert write_report(path, sections, quick=True, output_root=tmp_path / "out",
                        echo=False) == ["fast"]
    blocks = existing_blocks(path)
    assert "| quick |" in blocks["fast"] and "not run yet" in blocks["slow"]
