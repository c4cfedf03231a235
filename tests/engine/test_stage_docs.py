"""docs/stages.md's parameter tables: generated from each stage's Params, never stale."""

from typer.testing import CliRunner

from hoi_pipeline.cli import app
from hoi_pipeline.engine.config import load_pipeline
from hoi_pipeline.engine.describe import PARAMS_BEGIN, PARAMS_END, params_markdown, params_section, with_params_section
from tests.conftest import REPO

cli = CliRunner()


def test_the_tables_in_docs_stages_md_are_those_the_params_give():
    section = params_section((REPO / "docs" / "stages.md").read_text())
    assert section is not None, f"docs/stages.md has no {PARAMS_BEGIN} ... {PARAMS_END} section: run `make stage-docs`"
    assert section == params_markdown(load_pipeline(REPO / "pipeline.yaml")), \
        "docs/stages.md's parameter tables are stale: run `make stage-docs`"


def test_tables_give_type_minimum_default_key_and_help_and_a_shared_module_once(toy):
    text = toy.yaml.read_text().replace("profiles:", "  again:\n    module: tests.engine.toy_stages\n"
                                        "    description: the source again\n    params: {n: 3}\n"
                                        "    outputs: [values]\nprofiles:")
    toy.yaml.write_text(text)
    md = params_markdown(load_pipeline(toy.yaml))
    assert md.startswith(PARAMS_BEGIN) and md.endswith(PARAMS_END + "\n")
    assert "| `workers` | int >= 1 | `2` | no |  |" in md
    assert "| `comment` | str | `\"\"` | yes | hashed, but does not change the output |" in md
    assert "| `offset` | float | `0.0` | unless default | added to every value; out of the key at 0 |" in md
    assert "**again** (tests.engine.toy_stages) has the params of source; pipeline.yaml sets n: `3`." in md
    assert md.count("### source (tests.engine.toy_stages)") == 1


def test_the_section_is_replaced_in_place_or_appended(tmp_path, toy):
    section = f"{PARAMS_BEGIN}\nnew\n{PARAMS_END}\n"
    assert with_params_section("# Doc\n\nprose\n", section) == f"# Doc\n\nprose\n\n{section}"
    old = f"# Doc\n\n{PARAMS_BEGIN}\nold\n{PARAMS_END}\n\n## After\n"
    assert with_params_section(old, section) == f"# Doc\n\n{section}## After\n"
    doc = tmp_path / "stages.md"
    doc.write_text("# Doc\n")
    for _ in range(2):  # a second update leaves the file as the first wrote it
        out = cli.invoke(app, ["stages", "--params", "--update", str(doc), "--pipeline", str(toy.yaml)])
        assert out.exit_code == 0, out.stderr
        assert doc.read_text() == "# Doc\n\n" + params_markdown(load_pipeline(toy.yaml))
    printed = cli.invoke(app, ["stages", "--params", "--pipeline", str(toy.yaml)]).stdout
    assert printed == params_markdown(load_pipeline(toy.yaml))
    out = cli.invoke(app, ["stages", "--update", str(doc), "--pipeline", str(toy.yaml)])
    assert out.exit_code == 1 and "--update FILE goes with --params" in out.stderr
