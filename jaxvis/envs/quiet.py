"""Silences PyBullet's C-level start-up lines unless ``JAXVIS_VERBOSE`` is set.

PyBullet's C extension prints ``pybullet build time: ...`` when it is first imported in a
process and ``argv[0]=`` at ``connect(...)``. C code writes straight to file descriptors 1 and 2,
bypassing ``sys.stdout``/``sys.stderr``, so ``contextlib.redirect_stdout`` cannot catch them;
``silenced_fds`` points the descriptors themselves at ``os.devnull`` instead. Every env worker
process imports and connects afresh, so without this each worker repeats the lines. The switch
is an environment variable because spawned workers inherit it (the CLI sets it for
``--verbose``).
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
from collections.abc import Iterator

VERBOSE_ENV = "JAXVIS_VERBOSE"


def verbose() -> bool:
    """True when ``JAXVIS_VERBOSE`` is set to a non-empty value other than "0"."""
    return os.environ.get(VERBOSE_ENV, "") not in ("", "0")


def _flush() -> None:
    # Python's and C's stdio buffers must be empty whenever the descriptors move: text written
    # before belongs to the real output, text written inside (C stdout is block-buffered into a
    # pipe or file) would otherwise reach the real descriptor later, at exit.
    for stream in (sys.stdout, sys.stderr):
        if stream is not None:
            stream.flush()
    try:
        ctypes.CDLL(None).fflush(None)
    except (OSError, TypeError, AttributeError):  # no C runtime found this way (e.g. Windows)
        pass


@contextlib.contextmanager
def silenced_fds(fds: tuple[int, ...] = (1, 2)) -> Iterator[None]:
    """Redirects the OS-level file descriptors ``fds`` to ``os.devnull`` while inside."""
    _flush()
    saved = [os.dup(fd) for fd in fds]
    try:
        with open(os.devnull, "wb") as devnull:
            for fd in fds:
                os.dup2(devnull.fileno(), fd)
        yield
    finally:
        _flush()
        for fd, copy in zip(fds, saved, strict=True):
            os.dup2(copy, fd)
            os.close(copy)


def quiet() -> contextlib.AbstractContextManager[None]:
    """``silenced_fds()``, or a no-op when ``verbose()``; wrap PyBullet imports and connects."""
    return contextlib.nullcontext() if verbose() else silenced_fds()
