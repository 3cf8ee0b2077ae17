"""Dispersion expressions: ``KEY=EXPR``, parsed by a small parser (nothing is evaluated).

Grammar::

    dispersion := KEY "=" expr | "seed"
    KEY        := "seed" | SECTION "." FIELD [ "[" INDEX "]" ]
    expr       := NAME "(" [ value { "," value } ] ")" | "seed"
    value      := NUMBER | WORD | 'quoted' | "quoted" | "[" [ value { "," value } ] "]"

``WORD`` is any run of characters other than blanks, quotes, commas, brackets and
parentheses: a number if it reads as one, ``true``/``false``/``null`` as in YAML, else a
string (``choice(flat, default, maps/a.png)``). Quote a string that holds those characters.

Distributions (``rng`` is the run's own :class:`numpy.random.Generator`):

=============================  ==========================================================
``normal(mean, std)``          Gaussian
``truncnormal(mean, std, lo, hi)``  Gaussian restricted to ``[lo, hi]`` (inverse-CDF draw)
``uniform(low, high)``         uniform on ``[low, high)``
``randint(low, high)``         integer, ``low ≤ n ≤ high``
``choice(a, b, ...)``          one of the values, equally likely (numbers, words, lists)
``seed`` or ``seed()``         a fresh run seed in ``[0, 2^32)``; only for the key ``seed``
=============================  ==========================================================

A numeric distribution (all but ``choice`` and ``seed``) on a key whose value is a list (e.g.
``plant.thruster_force_scale``, 8 values) draws each element independently; ``KEY[i]``
disperses element ``i`` alone. ``choice`` always picks a whole value.
"""

from __future__ import annotations

import difflib
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from pydantic import BaseModel
from scipy.special import ndtr, ndtri

from flatfloor.campaign.errors import CampaignError
from flatfloor.config import ROLE_TYPES, SECTIONS, Config, section_keys

Value = Any
"""A dispersed value: a number, a string, a bool, None, or a list of them."""

__all__ = [
    "Choice",
    "Dispersion",
    "Distribution",
    "Normal",
    "RandInt",
    "Seed",
    "TruncNormal",
    "Uniform",
    "format_value",
    "parse_dispersion",
]


def format_value(v: Value) -> str:
    """A value as it is written in expressions, columns and fingerprints."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if v is None:
        return "null"
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(format_value(x) for x in v) + "]"
    if isinstance(v, str):
        return v if _WORD_SAFE.fullmatch(v) and _scalar(v) == v else repr(v)
    return str(v)


# ----------------------------------------------------------------------------- distributions


@dataclass(frozen=True)
class Distribution:
    """A distribution of one value (or of each element of a list, when ``elementwise``)."""

    name: ClassVar[str] = ""
    elementwise: ClassVar[bool] = True

    def draw(self, rng: np.random.Generator, size: int | None = None) -> Value:
        """One value, or a list of ``size`` independent values."""
        values = self._draw(rng, 1 if size is None else size)
        return values[0] if size is None else values

    def _draw(self, rng: np.random.Generator, n: int) -> list[Value]:
        raise NotImplementedError

    def args(self) -> tuple[Value, ...]:
        raise NotImplementedError

    def __str__(self) -> str:
        return f"{self.name}({', '.join(format_value(a) for a in self.args())})"


@dataclass(frozen=True)
class Normal(Distribution):
    """Gaussian with mean ``mean`` and standard deviation ``std`` (≥ 0)."""

    name: ClassVar[str] = "normal"
    mean: float
    std: float

    def _draw(self, rng: np.random.Generator, n: int) -> list[Value]:
        return [float(v) for v in rng.normal(self.mean, self.std, size=n)]

    def args(self) -> tuple[Value, ...]:
        return (self.mean, self.std)


@dataclass(frozen=True)
class TruncNormal(Distribution):
    """Gaussian ``(mean, std)`` restricted to ``[low, high]``, drawn by inverting its CDF."""

    name: ClassVar[str] = "truncnormal"
    mean: float
    std: float
    low: float
    high: float

    def _draw(self, rng: np.random.Generator, n: int) -> list[Value]:
        a = (self.low - self.mean) / self.std
        b = (self.high - self.mean) / self.std
        # invert on the lower tail side, where ndtr is accurate (Φ(−a) for the upper tail)
        flip = a > 0
        lo, hi = (-b, -a) if flip else (a, b)
        u = rng.uniform(ndtr(lo), ndtr(hi), size=n)
        z = ndtri(u)
        z = -z if flip else z
        x = np.clip(self.mean + self.std * z, self.low, self.high)
        return [float(v) for v in x]

    def args(self) -> tuple[Value, ...]:
        return (self.mean, self.std, self.low, self.high)


@dataclass(frozen=True)
class Uniform(Distribution):
    """Uniform on ``[low, high)``."""

    name: ClassVar[str] = "uniform"
    low: float
    high: float

    def _draw(self, rng: np.random.Generator, n: int) -> list[Value]:
        return [float(v) for v in rng.uniform(self.low, self.high, size=n)]

    def args(self) -> tuple[Value, ...]:
        return (self.low, self.high)


@dataclass(frozen=True)
class RandInt(Distribution):
    """Integer uniform on ``low … high`` (both included)."""

    name: ClassVar[str] = "randint"
    low: int
    high: int

    def _draw(self, rng: np.random.Generator, n: int) -> list[Value]:
        return [int(v) for v in rng.integers(self.low, self.high, size=n, endpoint=True)]

    def args(self) -> tuple[Value, ...]:
        return (self.low, self.high)


@dataclass(frozen=True)
class Choice(Distribution):
    """One of ``options``, equally likely; always a whole value, never element-wise."""

    name: ClassVar[str] = "choice"
    elementwise: ClassVar[bool] = False
    options: tuple[Value, ...]

    def _draw(self, rng: np.random.Generator, n: int) -> list[Value]:
        picks = rng.integers(0, len(self.options), size=n)
        return [_copy(self.options[int(i)]) for i in picks]

    def args(self) -> tuple[Value, ...]:
        return self.options


@dataclass(frozen=True)
class Seed(Distribution):
    """A fresh run seed in ``[0, 2^32)``: each run's own, derived from the campaign seed."""

    name: ClassVar[str] = "seed"
    elementwise: ClassVar[bool] = False

    def _draw(self, rng: np.random.Generator, n: int) -> list[Value]:
        return [int(v) for v in rng.integers(0, 2**32, size=n)]

    def args(self) -> tuple[Value, ...]:
        return ()


def _copy(v: Value) -> Value:
    return [_copy(x) for x in v] if isinstance(v, list) else v


# ----------------------------------------------------------------------------- the dispersion


@dataclass(frozen=True)
class Dispersion:
    """``KEY=EXPR``: the config key (``section.field`` or ``seed``), an optional element
    index, the distribution, and the text as the user wrote it."""

    key: str
    index: int | None
    dist: Distribution
    source: str

    @property
    def name(self) -> str:
        """The key with its index: ``plant.thruster_force_scale[3]``."""
        return self.key if self.index is None else f"{self.key}[{self.index}]"

    @property
    def path(self) -> tuple[str, ...]:
        return tuple(self.key.split("."))

    def __str__(self) -> str:
        """The canonical form (used in fingerprints): ``plant.mass=normal(221.67, 5.0)``."""
        return f"{self.name}={self.dist}"


def _fail(text: str, problem: str) -> CampaignError:
    shown = text if len(text) <= 120 else text[:100] + f"… ({len(text)} characters)"
    return CampaignError(f"--disperse {shown!r}: {problem}")


_KEY = re.compile(r"(?P<key>seed|[A-Za-z_][A-Za-z0-9_]*(?:\.[A-Za-z_][A-Za-z0-9_]*){1,3})"
                  r"(?:\[(?P<index>\d+)\])?")
_TOKEN = re.compile(r"\s*(?:(?P<punct>[(),\[\]])|(?P<str>'[^']*'|\"[^\"]*\")|"
                    r"(?P<word>[^\s(),\[\]'\"]+))")
_WORD_SAFE = re.compile(r"[^\s(),\[\]'\"]+")
_INT = re.compile(r"[+-]?\d+")
_FLOAT = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")


def _scalar(word: str) -> Value:
    if _INT.fullmatch(word):
        return int(word)
    if _FLOAT.fullmatch(word):
        return float(word)
    low = word.lower()
    if low in ("true", "false"):
        return low == "true"
    if low in ("null", "none", "~"):
        return None
    return word


def _tokens(text: str, expr: str) -> list[tuple[str, Value]]:
    out: list[tuple[str, Value]] = []
    pos = 0
    while pos < len(expr):
        if not expr[pos:].strip():
            break
        m = _TOKEN.match(expr, pos)
        if m is None:
            raise _fail(text, f"cannot read {expr[pos:].strip()!r} (an unclosed quote?)")
        if m.group("punct"):
            out.append(("punct", m.group("punct")))
        elif m.group("str"):
            out.append(("value", m.group("str")[1:-1]))
        else:
            out.append(("word", m.group("word")))
        pos = m.end()
    return out


MAX_NESTING = 8
"""The deepest lists a dispersion expression may nest (``choice([[1, 2], [3, 4]])``: 2)."""

MAX_EXPRESSION = 10_000
"""The longest dispersion expression [characters]."""

INT_RANGE = (-(2**63), 2**63 - 1)
"""The integers ``randint`` can draw (numpy's int64)."""


class _Parser:
    def __init__(self, text: str, expr: str) -> None:
        self.text = text
        if len(expr) > MAX_EXPRESSION:
            raise _fail(text, f"the expression is {len(expr)} characters long (at most "
                              f"{MAX_EXPRESSION})")
        self.toks = _tokens(text, expr)
        self.i = 0
        self.depth = 0

    def peek(self) -> tuple[str, Value] | None:
        return self.toks[self.i] if self.i < len(self.toks) else None

    def take(self) -> tuple[str, Value]:
        tok = self.peek()
        if tok is None:
            raise _fail(self.text, "unexpected end of expression (a missing ')'?)")
        self.i += 1
        return tok

    def expect(self, p: str) -> None:
        kind, v = self.take()
        if kind != "punct" or v != p:
            raise _fail(self.text, f"expected {p!r}, found {format_value(v)!r}")

    def values_until(self, close: str) -> list[Value]:
        items: list[Value] = []
        tok = self.peek()
        if tok == ("punct", close):
            self.i += 1
            return items
        while True:
            items.append(self.value())
            kind, v = self.take()
            if kind == "punct" and v == close:
                return items
            if kind != "punct" or v != ",":
                raise _fail(self.text, f"expected ',' or {close!r}, found {format_value(v)!r}")

    def value(self) -> Value:
        kind, v = self.take()
        if kind == "punct":
            if v == "[":
                self.depth += 1
                if self.depth > MAX_NESTING:
                    raise _fail(self.text, f"lists nested more than {MAX_NESTING} deep")
                items = self.values_until("]")
                self.depth -= 1
                return items
            raise _fail(self.text, f"expected a value, found {v!r}")
        return _scalar(v) if kind == "word" else v

    def expression(self) -> tuple[str, list[Value]]:
        kind, name = self.take()
        if kind != "word" or not re.fullmatch(r"[A-Za-z_]+", str(name)):
            raise _fail(self.text, _EXPECTED)
        if self.peek() is None and name == "seed":
            return "seed", []
        self.expect("(")
        args = self.values_until(")")
        if self.peek() is not None:
            raise _fail(self.text, f"unexpected {format_value(self.peek()[1])!r} after ')'")
        return str(name), args


_EXPECTED = ("expected a distribution: normal(mean, std), truncnormal(mean, std, low, high), "
             "uniform(low, high), randint(low, high), choice(a, b, ...) or seed")

_ARITY = {"normal": 2, "truncnormal": 4, "uniform": 2, "randint": 2, "seed": 0}
_ARGNAMES = {
    "normal": "mean, std",
    "truncnormal": "mean, std, low, high",
    "uniform": "low, high",
    "randint": "low, high",
    "seed": "",
}


def _numbers(text: str, name: str, args: Sequence[Value], integer: bool = False) -> list[Any]:
    out = []
    for a in args:
        ok = isinstance(a, int) if integer else isinstance(a, int | float)
        if isinstance(a, bool) or not ok:
            kind = "an integer" if integer else "a number"
            raise _fail(text, f"{name}: {format_value(a)!r} is not {kind}")
        if not integer and not math.isfinite(a):
            raise _fail(text, f"{name}: {format_value(a)} is not a finite number")
        out.append(int(a) if integer else float(a))
    return out


def _distribution(text: str, name: str, args: list[Value]) -> Distribution:
    if name == "choice":
        if not args:
            raise _fail(text, "choice needs at least one value")
        return Choice(tuple(args))
    if name not in _ARITY:
        raise _fail(text, f"unknown distribution {name!r}; {_EXPECTED}")
    if len(args) != _ARITY[name]:
        raise _fail(text, f"{name} takes {_ARITY[name]} arguments ({_ARGNAMES[name]}), "
                          f"got {len(args)}")
    if name == "seed":
        return Seed()
    if name == "randint":
        lo, hi = _numbers(text, name, args, integer=True)
        for v in (lo, hi):
            if not INT_RANGE[0] <= v <= INT_RANGE[1]:
                raise _fail(text, f"randint: {v} is outside the 64-bit integers")
        if hi - lo >= 2**63:
            raise _fail(text, "randint: the range is wider than 2^63")
        if lo > hi:
            raise _fail(text, f"randint: low {lo} is above high {hi}")
        return RandInt(lo, hi)
    nums = _numbers(text, name, args)
    if name in ("normal", "truncnormal") and nums[1] < 0:
        raise _fail(text, f"{name}: the standard deviation {format_value(nums[1])} is negative")
    if name == "normal":
        return Normal(*nums)
    if name == "uniform":
        if nums[0] > nums[1]:
            raise _fail(text, f"uniform: low {nums[0]!r} is above high {nums[1]!r}")
        return Uniform(*nums)
    mean, std, lo, hi = nums
    if not lo < hi:
        raise _fail(text, f"truncnormal: low {lo!r} must be below high {hi!r}")
    if std == 0:
        raise _fail(text, "truncnormal: the standard deviation must be positive")
    return TruncNormal(mean, std, lo, hi)


def _check_key(text: str, key: str) -> None:
    if key == "seed":
        return
    section, field, *sub = key.split(".")
    if section not in SECTIONS:
        close = difflib.get_close_matches(section, [*SECTIONS, "seed"], n=1, cutoff=0.6)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise _fail(text, f"unknown config section {section!r}{hint}")
    # of a role's section, the keys of any of its types: a draw's config is validated
    # against the type it names (a key of another type is an error naming both)
    fields = section_keys(section)
    if field not in fields:
        close = difflib.get_close_matches(field, fields, n=1, cutoff=0.6)
        hint = f" (did you mean {section}.{close[0]}?)" if close else ""
        raise _fail(text, f"unknown config key {key}{hint}")
    if sub:
        _check_nested(text, key, section, [field, *sub])


def _check_nested(text: str, key: str, section: str, parts: list[str]) -> None:
    """A key inside a sub-section (``plant.gas.isp``, ``floor.roughness.seed``): each part
    but the last a sub-section of the one before, the last one of its keys."""
    if section in ROLE_TYPES:
        raise _fail(text, f"{key}: keys inside a sub-section of {section} cannot be dispersed")
    model: Any = Config.model_fields[section].annotation
    where = section
    for part in parts[:-1]:
        field = model.model_fields.get(part)
        sub = None
        if field is not None:
            for cand in (field.annotation, *getattr(field.annotation, "__args__", ())):
                if isinstance(cand, type) and issubclass(cand, BaseModel):
                    sub = cand
        if sub is None:
            raise _fail(text, f"{where}.{part} is not a section with keys of its own")
        model, where = sub, f"{where}.{part}"
    if parts[-1] not in model.model_fields:
        close = difflib.get_close_matches(parts[-1], list(model.model_fields), n=1, cutoff=0.6)
        hint = f" (did you mean {where}.{close[0]}?)" if close else ""
        raise _fail(text, f"unknown config key {key}{hint}")


def parse_dispersion(text: str) -> Dispersion:
    """Parse ``KEY=EXPR`` (or the shorthand ``seed``).

    Raises
    ------
    CampaignError : one line naming the expression and what is wrong with it.
    """
    if text.strip() == "seed":
        return Dispersion("seed", None, Seed(), text)
    key_text, sep, expr = text.partition("=")
    key_text = key_text.strip()
    if not sep:
        raise _fail(text, "expected KEY=EXPR, e.g. plant.mass=normal(221.67, 5)")
    m = _KEY.fullmatch(key_text)
    if m is None:
        raise _fail(text, f"{key_text!r} is not a config key (section.key, section.key[i] "
                          "or seed)")
    key = m.group("key")
    index = int(m.group("index")) if m.group("index") is not None else None
    if key == "seed" and index is not None:
        raise _fail(text, "seed is a number, not a list")
    _check_key(text, key)
    if not expr.strip():
        raise _fail(text, _EXPECTED)
    name, args = _Parser(text, expr).expression()
    dist = _distribution(text, name, args)
    if isinstance(dist, Seed) and key != "seed":
        raise _fail(text, "seed draws a run seed and applies to the key seed only "
                          "(--disperse seed)")
    return Dispersion(key, index, dist, text)
