"""Seeds as a leading axis ``S``, added at the edge: agents never see it.

Two ways to run a per-seed function ``fn(state, *args)`` over states stacked on axis 0:
- ``"vmap"``: one jitted ``jax.vmap(fn)`` call, right for accelerators;
- ``"sequential"``: the jitted per-seed ``fn`` called once per seed on slices of the stacked
  arrays, results restacked. On XLA:CPU a vmapped CNN update over seeds (batched
  convolutions with different weights per seed) took about 2x the time of sequential calls
  (``benchmarks/update_throughput.py`` measures it), so ``"auto"`` picks sequential on the
  CPU and vmap elsewhere.
Both give the same numbers (tested), so the choice is about speed only.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp

SEED_PATHS = ("auto", "vmap", "sequential")


def resolve_seed_path(path: str, backend: str | None = None) -> str:
    """``"vmap"`` or ``"sequential"``; ``"auto"`` is sequential on the CPU, vmap elsewhere."""
    if path not in SEED_PATHS:
        raise ValueError(f"seed_path must be one of {SEED_PATHS}, got {path!r}")
    if path != "auto":
        return path
    return "sequential" if (backend or jax.default_backend()) == "cpu" else "vmap"


def num_seeds(tree: Any) -> int:
    """Size of the leading (seed) axis, which every leaf must share."""
    sizes = {leaf.shape[0] for leaf in jax.tree.leaves(tree)}
    if len(sizes) != 1:
        raise ValueError(f"leaves disagree on the seed axis: sizes {sorted(sizes)}")
    return sizes.pop()


def stack_seeds(trees: list[Any]) -> Any:
    """``[tree_0, ..., tree_{S-1}]`` -> one tree with a leading axis ``S``."""
    return jax.tree.map(lambda *leaves: jnp.stack(leaves), *trees)


def seed_slice(tree: Any, index: int) -> Any:
    """The tree of seed ``index`` (leading axis removed)."""
    return jax.tree.map(lambda leaf: leaf[index], tree)


# Seed ``index``'s slice in one dispatch (slicing leaf by leaf costs one op per leaf); the
# index is traced, so every seed shares one compiled program.
_seed_at = jax.jit(seed_slice)
_stack = jax.jit(stack_seeds)


def loop_seeds(fn: Callable) -> Callable:
    """Wraps a per-seed ``fn`` (jitted or a host function) to loop over the seed axis: per
    seed one dispatch to slice its arguments and ``fn``, then one to restack the results.
    A seed's slices are made just before its call and freed after it, so the loop holds
    one seed's copy of the arguments at a time, not every seed's."""

    def sequential(*args: Any) -> Any:
        seeds = num_seeds(args)
        return _stack([fn(*_seed_at(args, jnp.int32(i))) for i in range(seeds)])

    return sequential


def over_seeds(fn: Callable, path: str = "auto") -> Callable:
    """Wraps ``fn(*args)`` (per seed) to take and return trees with a leading seed axis.

    Every argument must carry the seed axis (split keys with ``jax.random.split(key, S)``;
    close over or ``functools.partial`` anything shared). Static options (e.g.
    ``deterministic``) must be bound before wrapping.
    """
    if resolve_seed_path(path) == "vmap":
        return jax.jit(jax.vmap(fn))
    return loop_seeds(jax.jit(fn))
