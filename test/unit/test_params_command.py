"""`vineyard-nav params`: the README's and docs/parameters.md's tables are the schema's."""

from __future__ import annotations

from pathlib import Path

from vineyard_nav.cli import main
from vineyard_nav.tools.params import NODES, SUMMARY, check, markdown, node_specs, plain

REPOSITORY = Path(__file__).resolve().parents[2]


def test_readme_and_parameter_reference_are_generated():
    stale = check([REPOSITORY / "README.md", REPOSITORY / "docs" / "parameters.md"])
    assert not stale, (f"stale parameter tables in {[str(p) for p in stale]}: run "
                       "`vineyard-nav params --write README.md docs/parameters.md`")


def test_every_parameter_is_listed():
    text = plain()
    for node in NODES:
        for spec in node_specs(node):
            assert f"  {spec.name} = " in text
    tables = markdown()
    for node in NODES:
        for spec in node_specs(node):
            assert f"| `{spec.name}` |" in tables


def test_shared_parameters_appear_once():
    tables = markdown()
    assert tables.count("| `max_linear_speed` |") == 1
    assert "### Shared by several nodes" in tables


def test_summary_names_exist():
    declared = {spec.name for node in NODES for spec in node_specs(node)}
    assert set(SUMMARY) <= declared


def test_one_node_and_check_exit_code(tmp_path, capsys):
    assert main(["params", "--node", "fallback_controller"]) == 0
    assert capsys.readouterr().out.startswith("fallback_controller:\n")
    stale = tmp_path / "x.md"
    stale.write_text("<!-- begin generated: vineyard-nav params --markdown --summary -->\n"
                     "old\n<!-- end generated: vineyard-nav params -->\n")
    assert main(["params", "--check", str(stale)]) == 1
    assert main(["params", "--write", str(stale), "--check", str(stale)]) == 0
