"""`vineyard-nav report`: the file layout, and --only keeping the other sections."""

from __future__ import annotations

import sys

from vineyard_nav.tools.report import SECTIONS, Section, existing_blocks, write_report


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
