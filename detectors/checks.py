"""The one check of option values: each options class names its fields' domains.

An options class validates itself in ``__post_init__`` with :func:`check`, giving each
checked field a :class:`Domain` (:func:`integer`, :func:`number`, :func:`one_of`). A
value outside its domain is an :class:`OptionError`, a ``ValueError`` that names the
field and what it expects, so that ``pipeline.config`` can name the config key too.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

__all__ = ["OptionError", "Domain", "integer", "number", "one_of", "check"]


class OptionError(ValueError):
    """A field's value outside its domain: the field's ``name``, its ``value`` and the ``domain``."""

    def __init__(self, name: str, value: Any, domain: Domain) -> None:
        super().__init__(f"{name} {value!r} must be {domain.expected}")
        self.name, self.value, self.domain = name, value, domain


@dataclass(frozen=True)
class Domain:
    """The values a field accepts: ``accepts(value)``, described as ``expected`` (e.g. "an int >= 1").

    ``kind`` is ``"range"`` for numbers and ``"choice"`` for names, so that a message can
    say "out of range" or "not valid".
    """

    accepts: Callable[[Any], bool]
    expected: str
    kind: str = "range"


def _is_int(value: Any) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def _is_real(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def integer(lo: int, hi: int | None = None, odd: bool = False) -> Domain:
    """An int (not a bool) ``>= lo`` and, when given, ``<= hi``; ``odd``: odd ints only."""
    def accepts(v: Any) -> bool:
        return _is_int(v) and lo <= v and (hi is None or v <= hi) and (not odd or v % 2 == 1)
    bound = f">= {lo}" if hi is None else f"in [{lo}, {hi}]"
    return Domain(accepts, f"an {'odd ' if odd else ''}int {bound}")


def number(lo: float = -math.inf, hi: float = math.inf, ends: str = "[]") -> Domain:
    """A real number (an int or a float, not a bool, not NaN) from ``lo`` to ``hi``;
    ``ends`` tells which ends belong to the interval: ``"[]"``, ``"(]"``, ``"[)"`` or ``"()"``."""
    low_closed, high_closed = ends[0] == "[", ends[1] == "]"

    def accepts(v: Any) -> bool:
        return (_is_real(v) and (lo <= v if low_closed else lo < v)
                and (v <= hi if high_closed else v < hi))
    if lo == -math.inf and hi == math.inf:
        bound = ""
    elif hi == math.inf:
        bound = f" {'>=' if low_closed else '>'} {lo}"
    elif lo == -math.inf:
        bound = f" {'<=' if high_closed else '<'} {hi}"
    else:
        bound = f" in {ends[0]}{lo}, {hi}{ends[1]}"
    return Domain(accepts, f"a number{bound}")


def one_of(choices: Iterable[str]) -> Domain:
    """One of the names ``choices`` (listed in the message in their order)."""
    names = tuple(choices)
    return Domain(lambda v: v in names, f"one of {', '.join(names)}", "choice")


def check(options: Any, **domains: Domain) -> None:
    """Raise :class:`OptionError` for the first field of ``options`` outside its domain."""
    for name, domain in domains.items():
        value = getattr(options, name)
        if not domain.accepts(value):
            raise OptionError(name, value, domain)
