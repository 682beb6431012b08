"""The one form of a rejected setting: ``Owner.name=value!r is not allowed; allowed: ...``.

Every config's ``__post_init__`` (``NetworkConfig``, ``HERConfig``, the agent configs,
``RunConfig``) raises ValueError through these, so the message names the field, its value and
what is allowed. No jaxvis imports: any module may import it without a cycle.

Type checks come first in every predicate (``is_real(v) and v > 0``), so a value of the wrong
type (a string for a float field) is rejected with this ValueError, not a TypeError from the
comparison.
"""

from __future__ import annotations

from typing import Any, NoReturn


def reject(owner: str, name: str, value: Any, allowed: str) -> NoReturn:
    """Raises ValueError ``'<owner>.<name>=<value!r> is not allowed; allowed: <allowed>'``."""
    raise ValueError(f"{owner}.{name}={value!r} is not allowed; allowed: {allowed}")


def check_field(owner: str, name: str, value: Any, ok: bool, allowed: str) -> None:
    """:func:`reject` unless ``ok``."""
    if not ok:
        reject(owner, name, value, allowed)


def is_int(value: Any) -> bool:
    """An int and not a bool (bool is an int subclass, never a count)."""
    return isinstance(value, int) and not isinstance(value, bool)


def is_real(value: Any) -> bool:
    """An int or a float and not a bool: what a float field accepts."""
    return isinstance(value, int | float) and not isinstance(value, bool)


def check_int(owner: str, name: str, value: Any, minimum: int) -> None:
    """An int ``>= minimum`` (allowed: ``'int >= <minimum>'``)."""
    check_field(owner, name, value, is_int(value) and value >= minimum, f"int >= {minimum}")


def check_bool(owner: str, name: str, value: Any) -> None:
    """True or False (not 0 or 1)."""
    check_field(owner, name, value, isinstance(value, bool), "True or False")


def check_choice(owner: str, name: str, value: Any, choices: tuple) -> None:
    """One of ``choices`` (allowed: ``'one of <choices>'``)."""
    check_field(owner, name, value, value in choices, f"one of {choices}")
