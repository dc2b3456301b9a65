"""One way to check a user-given value against what is allowed, with one-line errors.

A :class:`Bound` describes what a field accepts: a numeric interval (open or closed ends, optional
integer restriction, a unit for the message) or a set of choices.  :func:`check` returns the value
or raises a :class:`~pygrind.errors.ValidationError` subclass whose message names the field, the
value and what is allowed::

    check("rock.top_size_mm", -1.0, interval("[0.1, inf) mm"), ConfigError)
    # ConfigError: rock.top_size_mm = -1.0 is out of range; allowed [0.1, inf) mm

Numbers must be real numbers: nan and inf, bools and strings are refused; an integer field takes
only integers, of magnitude below 2^63.
"""
from __future__ import annotations

import functools
import math
import numbers
import re
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from .errors import ValidationError

INT_LIMIT = 2 ** 63           # |value| of an integer field must stay below this
SHOWN_LIMIT = 80              # characters of a user's value echoed in a message
MESSAGE_LIMIT = 400           # characters of a whole one-line message

#: unit of a field from its name's suffix (thesis interface units), for messages
_UNIT_SUFFIXES = (("Jmm_per_kg", "J*mm/kg"), ("J_per_kg", "J/kg"), ("per_min", "1/min"),
                  ("g_cm3", "g/cm3"), ("MPa", "MPa"), ("deg", "deg"), ("mm", "mm"), ("um", "um"),
                  ("min", "min"), ("kg", "kg"), ("s", "s"), ("m", "m"))


@dataclass(frozen=True)
class Bound:
    """What a field allows.  lo/hi None mean unbounded; choices, when given, replace the interval."""
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    integer: bool = False
    choices: tuple | None = None
    unit: str = ""

    def with_unit(self, unit: str) -> "Bound":
        return replace(self, unit=unit)

    def describe(self) -> str:
        """The allowed set as the messages print it: "(0, 1] mm" or "'a', 'b'"."""
        if self.choices is not None:
            return ", ".join(repr(c) for c in self.choices)
        lb = "(" if self.lo_open or self.lo is None else "["
        rb = ")" if self.hi_open or self.hi is None else "]"
        lo = "-inf" if self.lo is None else _num(self.lo)
        hi = "inf" if self.hi is None else _num(self.hi)
        kind = "an integer in " if self.integer else ""
        return f"{kind}{lb}{lo}, {hi}{rb}" + (f" {self.unit}" if self.unit else "")

    def contains(self, v: float) -> bool:
        """Whether a finite number lies inside the interval."""
        if self.lo is not None and (v <= self.lo if self.lo_open else v < self.lo):
            return False
        return not (self.hi is not None and (v >= self.hi if self.hi_open else v > self.hi))


def _num(x) -> str:
    """Shortest exact text of a bound: 0.1, 1e-08, 2000; repr where %g would round."""
    if isinstance(x, numbers.Integral):
        return str(int(x))
    s = f"{x:g}"
    return s if float(s) == x else repr(float(x))


def clip(text: str, limit: int = SHOWN_LIMIT) -> str:
    """text cut to at most limit characters, ending in '…' where it was cut."""
    return text if len(text) <= limit else text[:limit - 1] + "…"


def one_line(message: str, limit: int = MESSAGE_LIMIT) -> str:
    """message on one line (line breaks shown as spaces) of at most limit characters (:func:`clip`)."""
    return clip(" ".join(message.split()) if "\n" in message or "\r" in message else message, limit)


def shown(value) -> str:
    """repr of a user's value for a message, at most SHOWN_LIMIT characters; huge integers in
    scientific notation (their repr alone could be megabytes)."""
    v = value.item() if isinstance(value, np.generic) else value
    if isinstance(v, int) and not isinstance(v, bool) and abs(v) >= INT_LIMIT:
        return f"{float(v):.6g}" if v.bit_length() < 1024 else ("-" if v < 0 else "") + "a huge integer"
    if isinstance(v, str) and len(v) > SHOWN_LIMIT:
        return clip(repr(v[:SHOWN_LIMIT]))
    if isinstance(v, (list, tuple, dict)) and len(v) > SHOWN_LIMIT:
        return clip(f"{type(v).__name__} of {len(v)} items")
    try:
        return clip(repr(v))
    except RecursionError:
        return f"a {type(v).__name__} nested too deeply"


_INTERVAL_RE = re.compile(r"^\s*([\[(])\s*([^,]+?)\s*,\s*([^\])]+?)\s*([\])])\s*(.*?)\s*$")


@functools.lru_cache(maxsize=None)
def interval(text: str, integer: bool = False) -> Bound:
    """Bound from its printed form: "(0, 1]", "[0.1, inf) mm", "(-inf, inf)"."""
    m = _INTERVAL_RE.match(text)
    if not m:
        raise ValueError(f"not an interval: {text!r}")

    def end(s: str) -> float | None:
        return None if s in ("inf", "-inf") else (int(s) if re.fullmatch(r"-?\d+", s) else float(s))
    return Bound(end(m[2]), end(m[3]), m[1] == "(", m[4] == ")", integer, None, m[5])


def integer(lo: int | None = None, hi: int | None = None, hi_open: bool = False) -> Bound:
    """Integers in [lo, hi] (or [lo, hi) with hi_open)."""
    return Bound(lo, hi, False, hi_open, integer=True)


def choice(*options) -> Bound:
    """Exactly one of the given options."""
    return Bound(choices=tuple(options))


def unit_of(name: str) -> str:
    """Unit of a field named with its unit suffix: 'top_size_mm' -> 'mm', 'Eb_J_per_kg' -> 'J/kg'."""
    for suffix, unit in _UNIT_SUFFIXES:
        if name.endswith("_" + suffix):
            return unit
    return ""


def is_number(value) -> bool:
    """A real number that is not a bool (numpy scalars included)."""
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def problem(value, bound: Bound) -> str | None:
    """Why value is not allowed by bound ("is out of range", ...), None if it is."""
    if bound.choices is not None:
        ok = any(isinstance(value, type(c)) and isinstance(value, bool) == isinstance(c, bool) and value == c
                 for c in bound.choices)
        return None if ok else "is not allowed"
    if not is_number(value):
        return "is not a number"
    if bound.integer:
        if not isinstance(value, numbers.Integral):
            return "is not an integer"
        if abs(int(value)) >= INT_LIMIT:
            return "is too large"
    elif not math.isfinite(float(value)):
        return "is not finite"
    return None if bound.contains(value) else "is out of range"


def check(where: str, value: Any, bound: Bound, error: type[ValidationError] = ValidationError) -> Any:
    """value if bound allows it (ints stay ints, numpy scalars become Python numbers); otherwise
    error naming where, the value and the allowed set, on one line."""
    why = problem(value, bound)
    if why is not None:
        sep = ": " if bound.choices is not None else " "
        raise error(f"{where} = {shown(value)} {why}; allowed{sep}{bound.describe()}")
    return value.item() if isinstance(value, np.generic) else value


def check_array(where: str, values, bound: Bound, error: type[ValidationError] = ValidationError) -> np.ndarray:
    """values as a float array if every element is allowed by the (numeric) bound; otherwise error
    naming the first bad element."""
    try:
        a = np.asarray(values, float)
    except (TypeError, ValueError):
        raise error(f"{where} = {shown(values)} is not a number; allowed {bound.describe()}") from None
    bad = ~np.isfinite(a)
    if bound.lo is not None:
        bad |= (a <= bound.lo) if bound.lo_open else (a < bound.lo)
    if bound.hi is not None:
        bad |= (a >= bound.hi) if bound.hi_open else (a > bound.hi)
    if np.any(bad):
        check(where, float(a[bad].flat[0]), bound, error)
    return a


def check_type(where: str, value: Any, types: type | tuple, what: str,
               error: type[ValidationError] = ValidationError) -> Any:
    """value if it is an instance of types (a bool never counts as a number); otherwise error
    "where = value: expected what"."""
    if not isinstance(value, types) or isinstance(value, bool) and bool not in (
            types if isinstance(types, tuple) else (types,)):
        raise error(f"{where} = {shown(value)}: expected {what}")
    return value


def optional(where: str, value: Any, bound: Bound, error: type[ValidationError] = ValidationError) -> Any:
    """None, or check(where, value, bound, error)."""
    return None if value is None else check(where, value, bound, error)


def require(sec, key: str, section: str, error: type[ValidationError] = ValidationError) -> Any:
    """sec[key], or error "<section> <key> is required" (section e.g. "spec: [rate]")."""
    if key not in sec:
        raise error(f"{section} {key} is required")
    return sec[key]
