"""The parts of the documentation that are generated from the code, so that they cannot drift.

- :func:`subcommand_parser`: the argparse parser of each ``jaxvis`` subcommand (the
  ``jaxvis`` command's own when ``jaxvis.__main__`` exists, else today's script's), which the
  ``jaxvis-cli`` directive renders and ``tests/test_docs_snippets.py`` parses commands with;
- :func:`config_sections`: every field of the typed frozen configs reachable from
  ``RunConfig``, with its type, default, allowed values (the config's own validation asked
  with a value it must refuse) and description (the field's source comments), which the
  ``jaxvis-config`` directive renders; :func:`preset_rows` for ``jaxvis-presets``;
- :func:`api_members`: the modules and public names of the API reference (``jaxvis-api``),
  which ``tests/test_docs_api.py`` checks for docstrings.

Used by ``docs/conf.py`` as a Sphinx extension (:func:`setup`) and imported by the tests; it
needs no network and imports no Sphinx at module level.
"""

from __future__ import annotations

import argparse
import ast
import contextlib
import dataclasses
import importlib
import importlib.util
import inspect
import io
import pkgutil
import re
import sys
import textwrap
import tokenize
import types
import typing
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]

# ------------------------------------------------------------------------ the jaxvis command

# Subcommand -> the script that is its implementation today (relative to the repository) and
# a one-line summary, used when ``jaxvis.__main__`` does not exist yet. ``None``: no script
# (the commands table then names the command's module: :func:`same_as`).
SUBCOMMANDS: dict[str, tuple[str | None, str]] = {
    "train": ("experiments/run.py", "train one run: seasons, validation, checkpoints, resume"),
    "sweep": ("experiments/sweep.py", "run a sweep file's grid of runs, locally or on Ray"),
    "report": ("experiments/plot.py", "pool run directories: tables, claims and figures"),
    "visualize": ("experiments/visualize.py", "attention and Grad-CAM maps of a trained agent"),
    "eval": ("experiments/policy_modes.py", "a checkpoint's sampled and deterministic policy"),
    "chance": ("experiments/chance_levels.py", "the chance-level table of chance runs"),
    "record": (None, "render episodes of a trained policy to a GIF or MP4"),
}


class _Captured(Exception):
    def __init__(self, parser: argparse.ArgumentParser) -> None:
        super().__init__(parser.prog)
        self.parser = parser


def _subparsers(parser: argparse.ArgumentParser) -> argparse._SubParsersAction | None:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return action
    return None


def _is_leaf(parser: argparse.ArgumentParser) -> bool:
    """A parser with real options, not a dispatcher that passes the rest of argv on."""
    if _subparsers(parser) is not None:
        return False
    return not any(a.nargs in (argparse.REMAINDER, argparse.PARSER) for a in parser._actions)


@contextlib.contextmanager
def _capturing(subcommand: str | None) -> Iterator[None]:
    """Within it, the first leaf parser asked to parse (or ``subcommand``'s sub-parser of a
    dispatcher) raises :class:`_Captured`; dispatchers parse as usual."""
    original = argparse.ArgumentParser.parse_known_args

    def parse_known_args(self, args=None, namespace=None):
        sub = _subparsers(self)
        if sub is not None and subcommand in sub.choices:
            if _is_leaf(sub.choices[subcommand]):
                raise _Captured(sub.choices[subcommand])
        elif subcommand is None or _is_leaf(self):
            raise _Captured(self)
        return original(self, args, namespace)

    argparse.ArgumentParser.parse_known_args = parse_known_args
    try:
        yield
    finally:
        argparse.ArgumentParser.parse_known_args = original


def capture_parser(
    main: Callable[[list[str]], Any], argv: list[str], subcommand: str | None = None
) -> argparse.ArgumentParser | None:
    """The parser that ``main(argv)`` parses its options with, without running anything after
    the parse (None if ``main`` returns, exits or fails before parsing)."""
    quiet = contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO())
    with _capturing(subcommand), quiet[0], quiet[1]:
        try:
            main(argv)
        except _Captured as captured:
            return captured.parser
        except (Exception, SystemExit):
            return None
    return None


def command_module() -> types.ModuleType | None:
    """``jaxvis.__main__`` (the ``jaxvis`` command) once it exists, else None. Importing it
    must not run the command (an ``if __name__ == '__main__'`` guard)."""
    if importlib.util.find_spec("jaxvis.__main__") is None:
        return None
    module = importlib.import_module("jaxvis.__main__")
    return module if callable(getattr(module, "main", None)) else None


def load_script(relative: str) -> types.ModuleType:
    """A script of the repository (``experiments/plot.py``) imported as a module."""
    path = ROOT / relative
    name = "_jaxvis_docs_" + re.sub(r"\W", "_", relative.removesuffix(".py"))
    if name in sys.modules:
        return sys.modules[name]
    sys.path.insert(0, str(path.parent))  # the scripts import each other (visualize)
    try:
        spec = importlib.util.spec_from_file_location(name, path)
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    finally:
        sys.path.remove(str(path.parent))
    return module


def same_as(subcommand: str) -> str:
    """What runs ``jaxvis <subcommand>`` without the entry point, for the commands table: its
    script in a checkout (``python experiments/run.py``), else ``python -m MODULE`` where the
    command runs a module of its own (``jaxvis record``: ``jaxvis.recording``), else
    ``python -m jaxvis <subcommand>``, or that it is not in this build yet."""
    script, _ = SUBCOMMANDS[subcommand]
    if script is not None:
        return f"python {script}"
    module = command_module()
    commands = getattr(importlib.import_module("jaxvis.commands"), "COMMANDS", {}) if module else {}
    command = commands.get(subcommand)
    if command is None:
        return "(not in this build yet)"
    if not command.module.startswith("jaxvis.commands."):
        return f"python -m {command.module}"
    return f"python -m jaxvis {subcommand}"


def command_help() -> str | None:
    """What ``jaxvis --help`` prints, or None before ``jaxvis.__main__`` exists."""
    module = command_module()
    if module is None:
        return None
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.suppress(SystemExit):
        module.main(["--help"])
    return out.getvalue().rstrip() or None


def sweep_file(name: str) -> Path | None:
    """The shipped sweep file ``name`` (``kuka_headline``): in the package once it ships
    them, else in ``experiments/configs/``."""
    for folder in ("jaxvis/sweeps/configs", "experiments/configs"):
        path = ROOT / folder / f"{name}.yaml"
        if path.is_file():
            return path
    return None


def subcommand_parser(subcommand: str) -> tuple[argparse.ArgumentParser | None, str]:
    """``subcommand``'s parser with ``prog`` 'jaxvis <subcommand>', and where it came from:
    'jaxvis' (the command), the script's path, or why there is none (parser None)."""
    script, _ = SUBCOMMANDS[subcommand]
    module = command_module()
    parser, source = None, ""
    if module is not None:
        parser, source = capture_parser(module.main, [subcommand], subcommand), "jaxvis"
    if parser is None and script is not None:
        parser, source = capture_parser(load_script(script).main, []), script
    if parser is None:
        return None, f"`jaxvis {subcommand}` is not in this build yet"
    parser.prog = f"jaxvis {subcommand}"
    return parser, source


def claims_file() -> Path:
    """The paper's claims (``claims.yaml``), wherever the checkout keeps it."""
    found = sorted(p for p in ROOT.glob("*/**/claims.yaml") if "docs" not in p.parts)
    if not found:
        raise FileNotFoundError(f"no claims.yaml under {ROOT}")
    return found[0]


def figure_claims(figure: str) -> list[dict[str, Any]]:
    """The claims whose ``source`` cites ``figure`` ('Fig. 4')."""
    import yaml

    claims = yaml.safe_load(claims_file().read_text())["claims"]
    pattern = re.compile(re.escape(figure) + r"(?!\d)")
    return [c for c in claims if pattern.search(str(c.get("source", "")))]


def option_rows(parser: argparse.ArgumentParser) -> list[tuple[str, str, str]]:
    """(option with its metavar, help, default) for every argument but ``--help``."""
    formatter = parser._get_formatter()
    rows = []
    for action in parser._actions:
        if isinstance(action, argparse._HelpAction) or action.help == argparse.SUPPRESS:
            continue
        invocation = formatter._format_action_invocation(action)
        help_text = formatter._expand_help(action) if action.help else ""
        default = action.default
        shown = "" if default in (None, False, [], argparse.SUPPRESS) else repr(default)
        if isinstance(default, Path):
            shown = str(default)
        rows.append((invocation, " ".join(help_text.split()), shown))
    return rows


# --------------------------------------------------------------------------------- configs


@dataclasses.dataclass(frozen=True)
class FieldRow:
    """One config key of the reference."""

    key: str  # dotted, as ``--set`` takes it: agent.network.attention
    type: str
    default: str
    allowed: str
    description: str


@dataclasses.dataclass(frozen=True)
class ConfigSection:
    """The fields of one config class at one place of the tree (``prefix``)."""

    prefix: str  # 'agent.network.' ('' for the top)
    cls: type
    rows: tuple[FieldRow, ...]
    # For a class met under several parents (NetworkConfig under each agent config): the
    # parent class name -> {field: default} where its default differs from the class's own.
    parent_defaults: dict[str, dict[str, str]]


class _Refused:
    """A value no validation accepts: asking a config with it names what is allowed."""

    def __repr__(self) -> str:
        return "<refused>"

    __hash__ = object.__hash__


def _type_text(annotation: Any) -> str:
    if annotation is type(None):
        return "None"
    if isinstance(annotation, type):
        return annotation.__name__
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if origin in (types.UnionType, typing.Union):
        return " | ".join(_type_text(a) for a in args)
    if origin is tuple:
        inner = ", ".join("..." if a is Ellipsis else _type_text(a) for a in args)
        return f"tuple[{inner}]"
    return str(annotation).replace("typing.", "")


def _dataclasses_in(annotation: Any) -> list[type]:
    """The dataclasses an annotation names (``X``, ``X | None``, ``A | B``)."""
    if dataclasses.is_dataclass(annotation) and isinstance(annotation, type):
        return [annotation]
    args = typing.get_args(annotation)
    if typing.get_origin(annotation) in (types.UnionType, typing.Union):
        return [a for a in args if dataclasses.is_dataclass(a) and isinstance(a, type)]
    return []


def _owner(cls: type, name: str) -> type:
    """The class in ``cls``'s MRO whose body declares the field ``name``."""
    for klass in cls.__mro__:
        if name in klass.__dict__.get("__annotations__", {}):
            return klass
    return cls


def _clean_comment(text: str) -> str:
    text = text.strip().lstrip("#").strip()
    return re.sub(r"\s*#?\s*(fmt: (skip|off|on)|noqa(: [\w, ]+)?)$", "", text).strip()


def field_comments(klass: type) -> dict[str, str]:
    """Field name -> its comments in ``klass``'s source: the comment lines right above the
    field and the comment at the end of its line, joined."""
    source = textwrap.dedent("".join(inspect.getsourcelines(klass)[0]))
    lines = source.splitlines(keepends=True)
    tree = ast.parse(source)
    comments: dict[int, str] = {}  # line (1-based, in the class source) -> comment
    for token in tokenize.generate_tokens(io.StringIO(source).readline):
        if token.type == tokenize.COMMENT:
            comments[token.start[0]] = token.string
    body = tree.body[0].body
    result = {}
    for node in body:
        if not (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)):
            continue
        above, line = [], node.lineno - 1
        while line >= 1 and lines[line - 1].strip().startswith("#"):
            above.insert(0, _clean_comment(lines[line - 1]))
            line -= 1
        inline = [
            _clean_comment(comments[n])
            for n in range(node.lineno, node.end_lineno + 1)
            if n in comments and not lines[n - 1].strip().startswith("#")
        ]
        result[node.target.id] = " ".join(t for t in above + inline if t)
    return result


def _allowed(cls: type, base: Any, name: str, annotation: Any) -> str:
    """What ``cls``'s validation allows for ``name``: the ``allowed: ...`` of the ValueError
    that replacing the field by a :class:`_Refused` value raises."""
    probes: list[Any] = [_Refused()]
    if typing.get_origin(annotation) is tuple:
        probes.append((_Refused(),))  # a check that iterates before it type-checks
    for probe in probes:
        try:
            dataclasses.replace(base, **{name: probe})
        except ValueError as error:
            message, marker = str(error), "allowed: "
            if marker in message and f"{name}=" in message.split(marker)[0]:
                allowed = message.split(marker, 1)[1]
                return re.sub(r"\s*\(it is [^)]*\)$", "", allowed).strip()
        except Exception:  # noqa: BLE001, S112 - a check that compares before it type-checks
            continue
        else:
            if annotation is bool:
                return "True or False (not checked)"
            return f"any {_type_text(annotation)} (not checked)"
    if annotation is bool:
        return "True or False"
    return f"{_type_text(annotation)} (see {cls.__name__}.__post_init__)"


def _default_text(field: dataclasses.Field) -> tuple[str, Any]:
    if field.default is not dataclasses.MISSING:
        return repr(field.default), field.default
    if field.default_factory is not dataclasses.MISSING:
        value = field.default_factory()
        if dataclasses.is_dataclass(value):
            return f"{type(value).__name__}(...)", value
        return repr(value), value
    return "(required)", dataclasses.MISSING


def _base_instance(cls: type) -> Any:
    try:
        return cls()
    except Exception:  # noqa: BLE001 - a class with required fields: no probing
        return None


def config_sections(root: type, prefix: str = "") -> list[ConfigSection]:
    """Every config class reachable from ``root`` through its fields, depth first, each once
    (at the first prefix it is met under), with its rows."""
    sections: dict[type, ConfigSection] = {}
    parents: dict[type, dict[str, dict[str, str]]] = {}

    queue: list[tuple[type, str, Any, str]] = [(root, prefix, None, "")]

    def visit(cls: type, at: str, parent_default: Any = None, parent: str = "") -> None:
        if cls in sections:
            if parent_default is not None:
                parents[cls][parent] = _differences(cls, parent_default)
            return
        hints = typing.get_type_hints(cls)
        base = _base_instance(cls)
        comments: dict[str, str] = {}
        for klass in reversed(cls.__mro__):
            if dataclasses.is_dataclass(klass) and klass is not object:
                with contextlib.suppress(OSError, TypeError):
                    comments.update(field_comments(klass))
        rows, nested = [], []
        for field in dataclasses.fields(cls):
            if not field.init:
                continue
            annotation = hints[field.name]
            default, value = _default_text(field)
            inner = _dataclasses_in(annotation)
            if inner:
                names = " or ".join(f"`{c.__name__}`" for c in inner)
                allowed = f"a {names} (its keys: `{at}{field.name}.*` below)"
                nested.extend((c, value) for c in inner)
            elif base is None:
                allowed = "True or False" if annotation is bool else _type_text(annotation)
            else:
                allowed = _allowed(cls, base, field.name, annotation)
            description = comments.get(field.name, "")
            rows.append(
                FieldRow(
                    f"{at}{field.name}", _type_text(annotation), default, allowed, description
                )  # fmt: skip
            )
        sections[cls] = ConfigSection(at, cls, tuple(rows), {})
        parents[cls] = {}
        if parent_default is not None:
            parents[cls][parent] = _differences(cls, parent_default)
        for child, value in nested:
            name = next(f.name for f in dataclasses.fields(cls) if child in
                        _dataclasses_in(hints[f.name]))  # fmt: skip
            default = value if isinstance(value, child) else None
            queue.append((child, f"{at}{name}.", default, cls.__name__))

    while queue:  # breadth first: the agent configs before the network config they share
        visit(*queue.pop(0))
    return [dataclasses.replace(s, parent_defaults=parents[c]) for c, s in sections.items()]


def _differences(cls: type, value: Any) -> dict[str, str]:
    """The fields whose value in ``value`` differs from ``cls()``'s."""
    base = _base_instance(cls)
    if base is None or not isinstance(value, cls):
        return {}
    return {
        f.name: repr(getattr(value, f.name))
        for f in dataclasses.fields(cls)
        if getattr(value, f.name) != getattr(base, f.name)
    }


def _flat(data: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    flat = {}
    for name, value in data.items():
        if isinstance(value, dict):
            flat.update(_flat(value, f"{prefix}{name}."))
        else:
            flat[f"{prefix}{name}"] = value
    return flat


def preset_rows() -> tuple[list[str], list[tuple[str, ...]]]:
    """The presets (``RunConfig``'s ``--preset`` choices) and, per algorithm and config key
    that a preset other than the first changes, the key's value under each preset: the
    configs ``jaxvis train --algo A --preset P`` resolves to, compared."""
    from jaxvis.training import config as run_config

    presets = list(run_config.PRESETS)
    chance = set(getattr(run_config, "CHANCE_ALGOS", ()))
    rows = []
    for algo in (a for a in run_config.ALGOS if a not in chance):
        resolved = [
            _flat(run_config.config_to_dict(run_config.build_run_config({"algo": algo,
                                                                          "preset": p})))
            for p in presets
        ]  # fmt: skip
        for key in resolved[0]:
            values = [repr(r.get(key)) for r in resolved]
            if len(set(values)) > 1:
                rows.append((algo, key, *values))
    return presets, rows


# ----------------------------------------------------------------------------- API reference

# The pages of the API reference: a page per package; every other module of jaxvis (and any
# module added later) goes on the 'jaxvis' page, so a new module is documented without an
# edit here. Modules whose import runs something are never imported.
API_PAGES = (
    "jaxvis.envs",
    "jaxvis.networks",
    "jaxvis.agents",
    "jaxvis.losses",
    "jaxvis.replay",
    "jaxvis.training",
    "jaxvis",
)
NEVER_IMPORTED = ("__main__",)


def _modules(package: str) -> list[str]:
    """``package`` and its submodules, the package first, then its own modules before its
    subpackages' (alphabetical within each)."""
    module = importlib.import_module(package)
    names = [package]
    if hasattr(module, "__path__"):
        found = [m for m in pkgutil.walk_packages(module.__path__, package + ".")]
        names += [m.name for m in found if m.name.rsplit(".", 1)[-1] not in NEVER_IMPORTED]
    return names


def page_modules() -> dict[str, list[str]]:
    """Page -> its modules: a package's page has it and its submodules; the 'jaxvis' page the
    modules no other page has."""
    pages, taken = {}, set()
    for page in API_PAGES:
        if page == "jaxvis":
            continue
        pages[page] = _modules(page)
        taken.update(pages[page])
    pages["jaxvis"] = [m for m in _modules("jaxvis") if m not in taken]
    return {page: pages[page] for page in API_PAGES}


def public_names(module: types.ModuleType) -> list[str]:
    """``__all__``, or the functions and classes the module defines whose names do not start
    with ``_``; submodules (``jaxvis.replay.her``) are documented as modules, not names."""
    names = getattr(module, "__all__", None)
    if names is None:
        names = [
            name
            for name, value in vars(module).items()
            if not name.startswith("_")
            and (inspect.isfunction(value) or inspect.isclass(value))
            and getattr(value, "__module__", None) == module.__name__
        ]
    return [n for n in names if not inspect.ismodule(getattr(module, n, None))]


def is_code(module: str, name: str) -> bool:
    """Whether ``module.name`` is a function or class (data has no docstring of its own)."""
    value = getattr(importlib.import_module(module), name)
    return inspect.isfunction(value) or inspect.isclass(value) or inspect.isbuiltin(value)


def api_members() -> dict[str, list[str]]:
    """Module -> the public names documented there, in page order, each object once: at the
    first module that lists it (``jaxvis.networks.NetworkConfig``, not again under
    ``jaxvis.networks.factory``)."""
    seen: set[int] = set()
    members = {}
    for modules in page_modules().values():
        for name in modules:
            module = importlib.import_module(name)
            names = []
            for member in public_names(module):
                if member not in vars(module):  # loaded lazily: documented where defined
                    continue
                value = getattr(module, member)
                key = id(value)
                if (inspect.isclass(value) or callable(value)) and key in seen:
                    continue
                seen.add(key)
                names.append(member)
            members[name] = names
    return members


# ------------------------------------------------------------------------------ Sphinx parts

# README anchors that moved into these pages: a link to ``../README.md#anchor`` from a
# page included as it is (docs/protocol.md) is pointed at the anchor's new page.
MOVED_README_ANCHORS = {
    "where-the-defaults-depart-from-the-original-and-the-switches-back": "choices.md",
}


def _rewrite_readme_links(app, docname: str, source: list[str]) -> None:
    def repoint(match: re.Match) -> str:
        anchor = match.group(1)
        page = MOVED_README_ANCHORS.get(anchor)
        return f"]({page}#{anchor})" if page else match.group(0)

    source[0] = re.sub(r"\]\(\.\./README\.md#([\w-]+)\)", repoint, source[0])


LIST_ITEM = re.compile(r"^(\s*)(?:[-*+]|\d+[.)])\s+\S")


def blank_lines_around_lists(lines: list[str]) -> list[str]:
    """Docstring lines with a blank line before a list that follows a paragraph and after a
    list that a dedented paragraph follows: Markdown allows both, reStructuredText neither."""
    out: list[str] = []
    item_indent: int | None = None
    for line in lines:
        match = LIST_ITEM.match(line)
        indent = len(line) - len(line.lstrip())
        if match:
            if (
                item_indent is None
                and out
                and out[-1].strip()
                and not out[-1].rstrip().endswith("::")
            ):
                out.append("")
            item_indent = len(match.group(1))
        elif item_indent is not None and line.strip() and indent <= item_indent:
            if out and out[-1].strip():
                out.append("")
            item_indent = None
        out.append(line)
    return out


def _indent(line: str) -> int:
    return len(line) - len(line.lstrip())


def literal_examples(lines: list[str]) -> list[str]:
    """Module docstring lines in which an indented block after a paragraph (the code's usage
    examples: ``Usage:``, a blank line, indented commands) is a literal block, as ``::``
    makes it in reStructuredText, instead of a block quote."""
    out: list[str] = []
    block_base: int | None = None  # inside an indented block after a line of this indent
    previous = ""  # the last non-blank line outside such blocks
    for index, line in enumerate(lines):
        if block_base is not None:
            if not line.strip() or _indent(line) > block_base:
                out.append(line)
                continue
            block_base = None
        opens = (
            line.strip()
            and index > 0
            and not lines[index - 1].strip()
            and previous.strip()
            and _indent(line) > _indent(previous)
            and not LIST_ITEM.match(previous)
        )
        if opens:
            marked = previous.rstrip().endswith("::") or previous.lstrip().startswith("..")
            if not marked:
                at = max(i for i, text in enumerate(out) if text.strip())
                if out[at].rstrip().endswith(":"):
                    out[at] = out[at].rstrip() + ":"
                else:
                    out[at + 1 : at + 1] = ["", "::"]
            block_base = _indent(previous)
        elif line.strip():
            previous = line
        out.append(line)
    return out


# ``|x|`` (an absolute value, Markdown-style) outside literals: a substitution in reST.
ABSOLUTE = re.compile(r"(?<![\w`|\\])\|([^|`\s](?:[^|`\n]*[^|`\s])?)\|(?![\w`|])")


def quote_spaced_literals(line: str) -> str:
    """An inline literal that starts or ends with a space (two backticks, space, slash, space,
    two backticks), which reST refuses, with its content in double quotes; a line with an odd
    number of double backticks is left alone."""
    parts = line.split("``")
    if len(parts) % 2 == 0:
        return line
    for index in range(1, len(parts), 2):
        if parts[index] and parts[index] != parts[index].strip():
            parts[index] = f'"{parts[index]}"'
    return "``".join(parts)


def _fix_docstring(app, what, name, obj, options, lines: list[str]) -> None:
    lines[:] = [quote_spaced_literals(ABSOLUTE.sub(r"\\|\1\\|", line)) for line in lines]
    if what == "module":
        lines[:] = literal_examples(lines)
    lines[:] = blank_lines_around_lists(lines)


def setup(app):  # pragma: no cover - exercised by the sphinx-build test
    """The ``jaxvis-cli``, ``jaxvis-commands``, ``jaxvis-config``, ``jaxvis-presets`` and
    ``jaxvis-api`` directives."""
    from jaxvis_directives import register

    register(app)
    app.connect("source-read", _rewrite_readme_links)
    app.connect("autodoc-process-docstring", _fix_docstring)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
