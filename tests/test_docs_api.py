"""The generated references cover what they claim: every public name of the API reference has
a docstring, every subcommand has its section in docs/cli.md, every config field its row."""

import dataclasses
import importlib
import inspect
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "docs" / "_ext"))
import jaxvis_docs  # noqa: E402


def test_every_public_name_has_a_docstring():
    missing = []
    for module_name, names in jaxvis_docs.api_members().items():
        module = importlib.import_module(module_name)
        if not (module.__doc__ or "").strip():
            missing.append(f"{module_name} (the module)")
        for name in names:
            value = getattr(module, name)
            if not (inspect.isfunction(value) or inspect.isclass(value)):
                continue  # data (constants, type aliases) has no docstring of its own
            if not (value.__doc__ or "").strip():
                missing.append(f"{module_name}.{name}")
    assert not missing, "public names without a docstring:\n" + "\n".join(missing)


def test_api_reference_covers_every_module():
    pages = jaxvis_docs.page_modules()
    listed = [m for modules in pages.values() for m in modules]
    assert len(listed) == len(set(listed))
    for page in jaxvis_docs.API_PAGES:
        stem = "jaxvis" if page == "jaxvis" else page.removeprefix("jaxvis.")
        text = (ROOT / "docs" / "api" / f"{stem}.md").read_text()
        assert f".. jaxvis-api:: {page}" in text, page
    for module in ("jaxvis.networks", "jaxvis.agents", "jaxvis.replay.her", "jaxvis.stats"):
        assert module in listed, module


def test_every_subcommand_has_a_section():
    text = (ROOT / "docs" / "cli.md").read_text()
    for name in jaxvis_docs.SUBCOMMANDS:
        assert f"## jaxvis {name}\n" in text and f"```{{jaxvis-cli}} {name}\n" in text, name
    commands = getattr(importlib.import_module("jaxvis"), "__path__", None)
    if commands is not None and importlib.util.find_spec("jaxvis.commands") is not None:
        table = getattr(importlib.import_module("jaxvis.commands"), "COMMANDS", None)
        if table is not None:
            assert set(table) == set(jaxvis_docs.SUBCOMMANDS)


def test_the_subcommands_that_exist_have_parsers():
    for name, (script, _) in jaxvis_docs.SUBCOMMANDS.items():
        parser, source = jaxvis_docs.subcommand_parser(name)
        if script is not None:
            assert parser is not None, f"jaxvis {name}: {source}"
        if parser is not None:
            assert parser.prog == f"jaxvis {name}"
            assert jaxvis_docs.option_rows(parser), name


def test_config_reference_has_every_field():
    from jaxvis.networks import NetworkConfig
    from jaxvis.training.config import AGENT_CONFIGS, RunConfig

    sections = {s.cls: s for s in jaxvis_docs.config_sections(RunConfig)}
    for cls in (RunConfig, NetworkConfig, *AGENT_CONFIGS.values()):
        keys = [row.key.rsplit(".", 1)[-1] for row in sections[cls].rows]
        assert keys == [f.name for f in dataclasses.fields(cls) if f.init], cls
    rows = {row.key: row for s in sections.values() for row in s.rows}
    assert rows["algo"].allowed.startswith("one of ("), rows["algo"]
    assert rows["agent.network.attention"].default == "'none'"
    assert "luong" in rows["agent.network.attention"].allowed
    assert rows["agent.gamma"].description, "the field comments are the descriptions"


def test_field_comments_are_read_from_the_source():
    @dataclasses.dataclass(frozen=True)
    class Example:
        # above, line one
        # above, line two
        a: int = 1  # inline
        b: str = "x"
        c: float = 0.5  # only inline  # fmt: skip

    comments = jaxvis_docs.field_comments(Example)
    assert comments == {"a": "above, line one above, line two inline", "b": "",
                        "c": "only inline"}  # fmt: skip


def test_docstring_fixes():
    lines = ["Text:", "- a", "  b", "After."]
    assert jaxvis_docs.blank_lines_around_lists(lines) == ["Text:", "", "- a", "  b", "", "After."]
    lines = ["Usage:", "", "    jaxvis train", "        --x", "", "After."]
    assert jaxvis_docs.literal_examples(lines)[0] == "Usage::"
    assert jaxvis_docs.quote_spaced_literals("joined by `` / ``.") == 'joined by ``" / "``.'
    assert re.sub(jaxvis_docs.ABSOLUTE, r"\\|\1\\|", "the |mu| ``|x|``") == r"the \|mu\| ``|x|``"
