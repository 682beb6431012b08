"""The sweep file: a YAML grid over ``jaxvis train``'s options expanded into points, each a
:class:`RunConfig` built at expansion, so a bad file fails before any run (format in
``jaxvis/sweeps/__init__.py``). The shipped files live in ``jaxvis/sweeps/configs/`` and are
named on the command line by their stem (``kuka_headline``) or by path.
"""

from __future__ import annotations

import dataclasses
import importlib.resources
import itertools
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from jaxvis.training.config import NETWORK_OPTIONS, RUN_OPTIONS, RunConfig, build_run_config

POINT_OPTIONS = (*RUN_OPTIONS, *NETWORK_OPTIONS, "preset", "set", "seed_block")
FILE_KEYS = ("name", "description", "base", "points", "grid", "gpus")
SHIPPED_SUFFIX = ".yaml"
CHECKOUT_DIR = Path("experiments", "configs")  # the shipped files' old home (a link to them)


@dataclasses.dataclass(frozen=True)
class SweepPoint:
    """One run of a sweep: its directory name, run options and the config they build."""

    name: str
    options: dict[str, Any]  # run option dests -> values; 'set' maps dotted keys
    config: RunConfig

    def blocks(self) -> tuple[RunConfig, ...]:
        """The point's seed blocks: ``config`` with ``seed``/``seeds`` of each block of
        ``seed_block`` seeds (all of them when it is not given), in seed order."""
        config = self.config
        size = self.options.get("seed_block") or config.seeds
        return tuple(
            dataclasses.replace(
                config, seed=config.seed + start, seeds=min(size, config.seeds - start)
            )
            for start in range(0, config.seeds, size)
        )


@dataclasses.dataclass(frozen=True)
class Sweep:
    """An expanded sweep file: its name, description and points in file order, and the
    GPUs each point asks a Ray cluster for (``gpus``; 0: none, the CPU)."""

    name: str
    description: str
    points: tuple[SweepPoint, ...]
    gpus: float = 0.0

    def __post_init__(self) -> None:
        gpus = self.gpus
        if isinstance(gpus, bool) or not isinstance(gpus, int | float) or not 0 <= gpus < 1e6:
            _fail(self.name, f"gpus={gpus!r} is not allowed; allowed: a number >= 0")


def _fail(source: str, message: str) -> None:
    raise ValueError(f"sweep {source}: {message}")


def normalise_options(source: str, options: Any) -> dict[str, Any]:
    """``options`` with '-' in keys read as '_'; unknown keys raise ValueError naming them."""
    if not isinstance(options, Mapping):
        _fail(source, f"expected a mapping of run options, got {options!r}")
    normal = {str(key).replace("-", "_"): value for key, value in options.items()}
    unknown = sorted(set(normal) - {*POINT_OPTIONS, "name"})
    if unknown:
        _fail(source, f"unknown options {unknown}; allowed: {', '.join(POINT_OPTIONS)}, name")
    if "set" in normal and not isinstance(normal["set"], Mapping):
        _fail(source, f"'set' must map dotted keys to values, got {normal['set']!r}")
    block = normal.get("seed_block")
    if block is not None and (isinstance(block, bool) or not isinstance(block, int) or block < 1):
        _fail(source, f"seed_block={block!r} is not allowed; allowed: an int >= 1")
    return normal


def merge_options(*layers: Mapping[str, Any]) -> dict[str, Any]:
    """Later layers win; their ``set`` mappings merge key by key."""
    merged: dict[str, Any] = {}
    for layer in layers:
        for key, value in layer.items():
            merged[key] = {**merged.get(key, {}), **value} if key == "set" else value
    return merged


def default_name(varying: Mapping[str, Any]) -> str:
    """A directory name from the options that vary between points: ``algo-ipg_her-future``."""
    parts = []
    for key, value in varying.items():
        if key == "set":
            parts += [f"{k}-{_text(v)}" for k, v in value.items()]
        else:
            parts.append(f"{key}-{_text(value)}")
    return "_".join(parts).replace("/", "-") or "default"


def _text(value: Any) -> str:
    return json.dumps(value) if isinstance(value, list | dict) else str(value)


def build_options(options: Mapping[str, Any]) -> RunConfig:
    """The RunConfig of a point's options (the train command's parsing, ``set`` as parsed
    values)."""
    flat = {k: v for k, v in options.items() if k not in ("set", "name", "seed_block")}
    return build_run_config({**flat, "set_values": options.get("set", {})})


def expand(data: Mapping[str, Any], source: str, overrides: Mapping[str, Any] = ()) -> Sweep:
    """The sweep of a parsed file: ``points x grid`` over ``base`` (``jaxvis.sweeps``).

    Raises:
        ValueError: unknown keys, a malformed grid, duplicate point names, or a point whose
            options do not build a RunConfig (the message names the point).
    """
    if not isinstance(data, Mapping):
        _fail(source, f"expected a mapping at the top, got {data!r}")
    unknown = sorted(set(data) - set(FILE_KEYS))
    if unknown:
        _fail(source, f"unknown keys {unknown}; allowed: {', '.join(FILE_KEYS)}")
    base = normalise_options(f"{source} base", data.get("base") or {})
    points = data.get("points") or [{}]
    if not isinstance(points, list):
        _fail(source, f"'points' must be a list of option mappings, got {points!r}")
    entries = [normalise_options(f"{source} points[{i}]", p) for i, p in enumerate(points)]
    combos = grid_combinations(source, data.get("grid") or {})
    extra = normalise_options(f"{source} overrides", dict(overrides))
    built = [_point(source, base, entry, combo, extra) for entry in entries for combo in combos]
    names = [point.name for point in built]
    repeated = sorted({name for name in names if names.count(name) > 1})
    if repeated:
        _fail(source, f"points share the run names {repeated}; give each a distinct 'name'")
    name = data.get("name") or Path(source).stem
    description = str(data.get("description", ""))
    return Sweep(str(name), description, tuple(built), data.get("gpus", 0.0))


def grid_combinations(source: str, grid: Any) -> list[dict[str, Any]]:
    """Every combination of the grid's option lists, in file order (last key fastest)."""
    grid = normalise_options(f"{source} grid", grid)
    for key, values in grid.items():
        if not isinstance(values, list) or not values:
            _fail(source, f"grid '{key}' must be a non-empty list, got {values!r}")
    keys = list(grid)
    return [dict(zip(keys, combo, strict=True)) for combo in itertools.product(*grid.values())]


def _point(
    source: str, base: dict, entry: dict, combo: dict, extra: Mapping[str, Any]
) -> SweepPoint:
    varying = merge_options({k: v for k, v in entry.items() if k != "name"}, combo)
    name = str(entry.get("name") or default_name(varying))
    options = merge_options(base, varying, extra)
    try:
        config = build_options(options)
    except ValueError as error:
        raise ValueError(f"sweep {source} point {name!r}: {error}") from None
    return SweepPoint(name=name, options=options, config=config)


def shipped_sweeps() -> dict[str, Path]:
    """The sweep files that ship with jaxvis, by name (file stem), in name order."""
    directory = Path(str(importlib.resources.files("jaxvis.sweeps") / "configs"))
    return {path.stem: path for path in sorted(directory.glob(f"*{SHIPPED_SUFFIX}"))}


def sweep_path(name_or_path: str | Path) -> Path:
    """The file a sweep argument names: an existing path, else a shipped sweep's name
    (``kuka_headline``, with or without ``.yaml``) or its path in a checkout
    (``experiments/configs/kuka_headline.yaml``, which the README's commands give), so those
    commands work where jaxvis is installed from a wheel.

    Raises:
        ValueError: neither; the message lists the shipped names.
    """
    path = Path(name_or_path)
    if path.is_file():
        return path
    shipped = shipped_sweeps()
    stem = path.name.removesuffix(SHIPPED_SUFFIX)
    if path.parent in (Path("."), CHECKOUT_DIR) and stem in shipped:
        return shipped[stem]
    raise ValueError(
        f"sweep file {str(name_or_path)!r} could not be read: no such file, and no shipped "
        f"sweep has that name; shipped: {', '.join(shipped)}"
    )


def load_sweep(path: str | Path, overrides: Mapping[str, Any] = ()) -> Sweep:
    """The expanded sweep of a YAML file (a path or a shipped name, :func:`sweep_path`),
    with ``overrides`` applied to every point."""
    path = sweep_path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as error:
        raise ValueError(f"sweep file {str(path)!r} could not be read: {error}") from None
    return expand(data, str(path), overrides)
