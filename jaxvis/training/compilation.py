"""JAX's persistent compilation cache for runs, and the seconds a process spends compiling.

A run compiles the same programs every time it starts (the act function, the update's
epochs, validation): with the cache on, a second run of a config, a resumed run and every
run of a sweep load them from disk instead. The cache is on by default for ``run.py`` and
sweeps, in ``$XDG_CACHE_HOME/jaxvis/jax`` (``~/.cache/jaxvis/jax``); ``--compile-cache off``
or ``JAXVIS_COMPILE_CACHE=off`` turn it off, and ``JAXVIS_COMPILE_CACHE=DIR`` moves it (the
test suite turns it off, so its thousands of tiny programs are not kept). JAX treats the cache
as trusted code: keep it in a directory only you can write.
"""

from __future__ import annotations

import os
from pathlib import Path

import jax

CACHE_ENV = "JAXVIS_COMPILE_CACHE"
# Programs that compile faster than this are not worth a disk entry.
MIN_COMPILE_SECONDS = 0.5
_BACKEND_COMPILE_EVENT = "/jax/core/compile/backend_compile_duration"
_CACHE_HIT_EVENT = "/jax/compilation_cache/cache_hits"
_compile_seconds = 0.0
_cache_hits = 0


def default_cache_dir() -> Path | None:
    """``$JAXVIS_COMPILE_CACHE`` (None for 'off'), else ``$XDG_CACHE_HOME/jaxvis/jax``."""
    chosen = os.environ.get(CACHE_ENV)
    if chosen is not None:
        return None if chosen == "off" else Path(chosen)
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "jaxvis" / "jax"


def enable_cache(path: Path) -> None:
    """Turns the persistent cache on in ``path`` for the rest of the process (call it before
    the first compilation)."""
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_SECONDS)


def _count(event: str, duration: float, **_: object) -> None:
    global _compile_seconds
    if event == _BACKEND_COMPILE_EVENT:
        _compile_seconds += duration


def _count_hit(event: str, **_: object) -> None:
    global _cache_hits
    if event == _CACHE_HIT_EVENT:
        _cache_hits += 1


jax.monitoring.register_event_duration_secs_listener(_count)
jax.monitoring.register_event_listener(_count_hit)


def compile_seconds() -> float:
    """Seconds of XLA backend compilation in this process so far (a cache hit costs about
    the time to load the program)."""
    return _compile_seconds


def cache_hits() -> int:
    """Programs this process loaded from the persistent cache instead of compiling."""
    return _cache_hits
