"""Sphinx directives that render what :mod:`jaxvis_docs` generates from the code.

- ``jaxvis-commands``: the subcommands of ``jaxvis`` (and its ``--help`` once it exists);
- ``jaxvis-cli SUBCOMMAND``: the usage and a table of the options of one subcommand;
- ``jaxvis-config MODULE.CLASS``: a table per config class reachable from the class;
- ``jaxvis-presets``: the fields that ``--preset paper-table`` changes;
- ``jaxvis-sweep-file NAME``: a shipped sweep file and its path;
- ``jaxvis-claims FIGURE``: the paper's claims that cite a figure ('Fig. 4');
- ``jaxvis-api PACKAGE``: ``automodule`` with the public names of every module on the page
  (use it inside ``{eval-rst}``: it writes reStructuredText).
"""

from __future__ import annotations

import importlib
import re

import jaxvis_docs
from docutils import nodes
from docutils.statemachine import StringList
from sphinx.util.docutils import SphinxDirective
from sphinx.util.nodes import nested_parse_with_titles


def _inline(text: str) -> list[nodes.Node]:
    """Plain text with ``code`` (single or double backticks) as literals."""
    parts = re.split(r"``(.+?)``|`([^`]+)`", text)
    result: list[nodes.Node] = []
    for index, part in enumerate(parts):
        if part is None:
            continue
        if index % 3 == 0:
            result.append(nodes.Text(part))
        else:
            result.append(nodes.literal(part, part))
    return result


def _paragraph(text: str) -> nodes.paragraph:
    paragraph = nodes.paragraph()
    paragraph.extend(_inline(text))
    return paragraph


def _cell(text: str, code: bool = False) -> nodes.entry:
    entry = nodes.entry()
    if code and text:
        paragraph = nodes.paragraph()
        paragraph += nodes.literal(text, text)
        entry += paragraph
    else:
        entry += _paragraph(text)
    return entry


def _table(
    headers: list[str], rows: list[tuple], code_columns: tuple[int, ...] = ()
) -> nodes.table:
    table = nodes.table(classes=["jaxvis-generated"])
    group = nodes.tgroup(cols=len(headers))
    table += group
    for column, header in enumerate(headers):  # widths for the text builders; HTML fits
        longest = max([len(header), *(len(str(values[column])) for values in rows)])
        group += nodes.colspec(colwidth=min(max(longest, 6), 60))
    head = nodes.thead()
    group += head
    row = nodes.row()
    row.extend(_cell(h) for h in headers)
    head += row
    body = nodes.tbody()
    group += body
    for values in rows:
        row = nodes.row()
        row.extend(_cell(str(v), i in code_columns) for i, v in enumerate(values))
        body += row
    return table


def _import(path: str):
    module, _, name = path.rpartition(".")
    return getattr(importlib.import_module(module), name)


class CommandsDirective(SphinxDirective):
    """The subcommands, and ``jaxvis --help`` once the command exists."""

    def run(self) -> list[nodes.Node]:
        rows = []
        for name, (_, summary) in jaxvis_docs.SUBCOMMANDS.items():
            rows.append((f"jaxvis {name}", summary, jaxvis_docs.same_as(name)))
        result: list[nodes.Node] = [
            _table(["command", "what it does", "the same as"], rows, (0, 2))
        ]
        text = jaxvis_docs.command_help()
        if text is not None:
            result.append(_paragraph("`jaxvis --help` prints:"))
            result.append(nodes.literal_block(text, text, language="text"))
        return result


class ClaimsDirective(SphinxDirective):
    """The paper's claims that cite one figure, from the claims file."""

    required_arguments = 1
    final_argument_whitespace = True

    def run(self) -> list[nodes.Node]:
        claims = jaxvis_docs.figure_claims(self.arguments[0])
        self.env.note_dependency(str(jaxvis_docs.claims_file()))
        if not claims:
            return [_paragraph(f"No claim of the claims file cites {self.arguments[0]}.")]

        def label(value) -> str:
            return " or ".join(value) if isinstance(value, list) else str(value)

        rows = [
            (c["claim"], label(c["better"]), label(c["worse"]),
             "" if c.get("reported_gap") is None else f"{c['reported_gap']:+.2f}", c["source"])
            for c in claims
        ]  # fmt: skip
        where = jaxvis_docs.claims_file().relative_to(jaxvis_docs.ROOT)
        return [
            _paragraph(f"The claims of `{where}` that cite {self.arguments[0]}:"),
            _table(["claim", "better", "worse", "paper's gap", "source"], rows, (1, 2)),
        ]


class SweepFileDirective(SphinxDirective):
    """A shipped sweep file, with its path."""

    required_arguments = 1

    def run(self) -> list[nodes.Node]:
        path = jaxvis_docs.sweep_file(self.arguments[0])
        if path is None:
            raise self.error(f"no shipped sweep file {self.arguments[0]!r}")
        self.env.note_dependency(str(path))
        text = path.read_text()
        where = path.relative_to(jaxvis_docs.ROOT)
        return [
            _paragraph(f"The sweep file `{where}` (`jaxvis sweep {self.arguments[0]}`):"),
            nodes.literal_block(text, text, language="yaml"),
        ]


class CliDirective(SphinxDirective):
    """Usage and options of one subcommand, from its argparse parser."""

    required_arguments = 1

    def run(self) -> list[nodes.Node]:
        name = self.arguments[0]
        parser, source = jaxvis_docs.subcommand_parser(name)
        if parser is None:
            return [_paragraph(source + ".")]
        result: list[nodes.Node] = []
        if parser.description:
            result.append(_paragraph(" ".join(parser.description.split())))
        usage = parser.format_usage()
        result.append(nodes.literal_block(usage, usage, language="text"))
        rows = jaxvis_docs.option_rows(parser)
        result.append(_table(["option", "meaning", "default"], rows, (0, 2)))
        origin = "the jaxvis command" if source == "jaxvis" else f"`{source}`"
        result.append(_paragraph(f"Generated from the argparse parser of {origin}."))
        return result


class ConfigDirective(SphinxDirective):
    """A table per config class reachable from the given class."""

    required_arguments = 1

    def run(self) -> list[nodes.Node]:
        root = _import(self.arguments[0])
        result: list[nodes.Node] = []
        for section in jaxvis_docs.config_sections(root):
            keys = f"{section.prefix}*" if section.prefix else "top-level keys"
            anchor = nodes.make_id(f"config-{section.cls.__name__}")
            title = f"{section.cls.__name__} ({keys})"
            rubric = nodes.rubric(title, "", ids=[anchor])
            rubric.extend(_inline(f"`{section.cls.__name__}` (`{keys}`)"))
            result.append(rubric)
            doc = (section.cls.__doc__ or "").strip().split("\n\n")[0]
            where = f"`{section.cls.__module__}.{section.cls.__name__}`"
            result.append(_paragraph(f"{' '.join(doc.split())} ({where})"))
            if not section.rows:
                result.append(_paragraph("No fields."))
                continue
            rows = [(r.key, r.type, r.default, r.allowed, r.description) for r in section.rows]
            headers = ["key", "type", "default", "allowed", "description"]
            result.append(_table(headers, rows, (0, 1, 2)))
            changed = {p: d for p, d in section.parent_defaults.items() if d}
            if changed:
                fields = sorted({f for d in changed.values() for f in d})
                result.append(_paragraph(
                    f"The default `{section.prefix.rstrip('.')}` of each config that holds "
                    "one, where it differs from the defaults above:"
                ))  # fmt: skip
                rows = [
                    (f"{section.prefix}{f}", *(changed[p].get(f, "") for p in changed))
                    for f in fields
                ]
                result.append(_table(["key", *changed], rows, tuple(range(len(changed) + 1))))
        return result


class PresetsDirective(SphinxDirective):
    """What each ``--preset`` changes against the first (the default), per algorithm."""

    def run(self) -> list[nodes.Node]:
        presets, rows = jaxvis_docs.preset_rows()
        headers = ["algo", "key", *(f"--preset {p}" for p in presets)]
        return [_table(headers, rows, tuple(range(1, len(headers))))]


class ApiDirective(SphinxDirective):
    """``automodule`` of every module on an API page with its public names (reST)."""

    required_arguments = 1

    def run(self) -> list[nodes.Node]:
        page = self.arguments[0]
        members = jaxvis_docs.api_members()
        lines: list[str] = []
        for module in jaxvis_docs.page_modules()[page]:
            names = members[module]
            if module != page or page == "jaxvis":  # the page's title names its package
                title = f"``{module}``"
                lines += [title, "-" * len(title), ""]
            lines += [f".. currentmodule:: {module}", ""]
            summarised = [n for n in names if jaxvis_docs.is_code(module, n)]
            if summarised:
                lines += [".. autosummary::", ""] + [f"   {n}" for n in summarised] + [""]
            lines += [f".. automodule:: {module}"]
            if names:
                lines += [f"   :members: {', '.join(names)}"]
            lines += [""]
        container = nodes.section()
        container.document = self.state.document
        nested_parse_with_titles(self.state, StringList(lines, source=f"<api {page}>"), container)
        return container.children


def register(app) -> None:
    """Adds the directives to ``app``."""
    app.add_directive("jaxvis-commands", CommandsDirective)
    app.add_directive("jaxvis-cli", CliDirective)
    app.add_directive("jaxvis-config", ConfigDirective)
    app.add_directive("jaxvis-presets", PresetsDirective)
    app.add_directive("jaxvis-api", ApiDirective)
    app.add_directive("jaxvis-sweep-file", SweepFileDirective)
    app.add_directive("jaxvis-claims", ClaimsDirective)
