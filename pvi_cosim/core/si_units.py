"""Units as SI base-unit exponents, factor and offset, from an FMU's UnitDefinitions or a spelling.

FMI 2.0 and 3.0 define a unit by `<BaseUnit kg= m= s= A= K= mol= cd= rad= factor= offset=/>`, with
`value_SI = factor * value + offset`. Units are compared by that definition, not by their names: an
FMU's own `<UnitDefinitions>` come first, and a name it does not define is parsed (`kg.m/s2`,
`m/s^2`, `m.s-2`, `mm`, `J/(kg.K)`). Two units that differ only by a factor (mm and m) are reported
with the factor, so that a connection can be refused naming it, or accepted with `scale:`.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

BASES = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")


@dataclass(frozen=True)
class SiUnit:
    """A unit: exponents of the SI base units (in BASES order), `value_SI = factor * value + offset`."""

    exponents: tuple[float, ...] = (0.0,) * len(BASES)
    factor: float = 1.0
    offset: float = 0.0

    def __mul__(self, other: SiUnit) -> SiUnit:
        return SiUnit(tuple(a + b for a, b in zip(self.exponents, other.exponents, strict=True)),
                      self.factor * other.factor)

    def __pow__(self, n: float) -> SiUnit:
        return SiUnit(tuple(a * n for a in self.exponents), self.factor**n)

    def describe(self) -> str:
        """The base-unit form, e.g. `kg.m.s-2` (for messages)."""
        parts = [f"{b}{'' if e == 1 else f'{e:g}'}" for b, e in zip(BASES, self.exponents, strict=True) if e]
        text = ".".join(parts) or "1"
        if self.factor != 1.0:
            text = f"{self.factor:g}*{text}"
        return text + (f"{self.offset:+g}" if self.offset else "")


def _base(**exp: float) -> SiUnit:
    return SiUnit(tuple(float(exp.get(b, 0)) for b in BASES))


_ONE = SiUnit()
# Symbols the parser knows; a prefix (m, k, u, ...) may precede any of them except kg.
_SYMBOLS: dict[str, SiUnit] = {
    "1": _ONE, "m": _base(m=1), "s": _base(s=1), "A": _base(A=1), "K": _base(K=1),
    "mol": _base(mol=1), "cd": _base(cd=1), "rad": _base(rad=1), "kg": _base(kg=1),
    "g": SiUnit(_base(kg=1).exponents, 1e-3), "Hz": _base(s=-1), "N": _base(kg=1, m=1, s=-2),
    "Pa": _base(kg=1, m=-1, s=-2), "J": _base(kg=1, m=2, s=-2), "W": _base(kg=1, m=2, s=-3),
    "V": _base(kg=1, m=2, s=-3, A=-1), "C": _base(s=1, A=1), "Ohm": _base(kg=1, m=2, s=-3, A=-2),
    "F": _base(kg=-1, m=-2, s=4, A=2), "H": _base(kg=1, m=2, s=-2, A=-2), "T": _base(kg=1, s=-2, A=-1),
    "Wb": _base(kg=1, m=2, s=-2, A=-1), "S": _base(kg=-1, m=-2, s=3, A=2),
    "bar": SiUnit(_base(kg=1, m=-1, s=-2).exponents, 1e5), "min": SiUnit(_base(s=1).exponents, 60.0),
    "h": SiUnit(_base(s=1).exponents, 3600.0), "deg": SiUnit(_base(rad=1).exponents, math.pi / 180),
    "l": SiUnit(_base(m=3).exponents, 1e-3), "L": SiUnit(_base(m=3).exponents, 1e-3),
    "rpm": SiUnit(_base(rad=1, s=-1).exponents, 2 * math.pi / 60),
}
_SYMBOLS["Ω"] = _SYMBOLS["Ohm"]
_OFFSET_UNITS = {"degC": SiUnit(_base(K=1).exponents, 1.0, 273.15)}
_PREFIXES = {"p": 1e-12, "n": 1e-9, "u": 1e-6, "µ": 1e-6, "m": 1e-3, "c": 1e-2, "d": 1e-1,
             "k": 1e3, "M": 1e6, "G": 1e9}
_TOKEN = re.compile(r"\s*(?:(\()|(\))|([./*·])|([A-Za-zµΩ]+|1)(?:\^?(-?\d+(?:\.\d+)?)|\^\((-?\d+(?:\.\d+)?)\))?)")


def _symbol(name: str) -> SiUnit | None:
    if name in _SYMBOLS:
        return _SYMBOLS[name]
    if len(name) > 1 and name[0] in _PREFIXES and name[1:] in _SYMBOLS and name[1:] != "kg":
        unit = _SYMBOLS[name[1:]]
        return SiUnit(unit.exponents, unit.factor * _PREFIXES[name[0]])
    return None


def parse(spelling: str) -> SiUnit | None:
    """The unit a common spelling denotes (`kg.m/s2`, `m/s^2`, `m.s-2`, `J/(kg.K)`); None if unknown."""
    text = spelling.strip()
    if text in _OFFSET_UNITS:
        return _OFFSET_UNITS[text]
    try:
        unit, rest = _product(text, 0)
    except ValueError:
        return None
    return unit if rest == len(text) else None


def _product(text: str, pos: int) -> tuple[SiUnit, int]:
    """Parse factors joined by `.`, `*` or `/` until a `)` or the end; `/` divides by one factor."""
    unit, pos = _factor(text, pos)
    while pos < len(text):
        m = _TOKEN.match(text, pos)
        if m is None or m.group(2):
            break
        if not m.group(3):
            raise ValueError(text)
        nxt, pos = _factor(text, m.end())
        unit = unit * (nxt ** -1 if m.group(3) == "/" else nxt)
    return unit, pos


def _factor(text: str, pos: int) -> tuple[SiUnit, int]:
    m = _TOKEN.match(text, pos)
    if m is None:
        raise ValueError(text)
    if m.group(1):
        inner, pos = _product(text, m.end())
        close = _TOKEN.match(text, pos)
        if close is None or not close.group(2):
            raise ValueError(text)
        return inner, close.end()
    if not m.group(4):
        raise ValueError(text)
    unit = _symbol(m.group(4))
    if unit is None:
        raise ValueError(text)
    power = m.group(5) or m.group(6)
    exponent = float(power) if power else 1.0
    return unit**exponent, m.end()


def definitions(unit_defs: Iterable[Any]) -> dict[str, SiUnit]:
    """The units a model description defines (fmpy's `ModelDescription.unitDefinitions`), by name.

    A unit without a BaseUnit says nothing about its dimension and is left to the parser.
    """
    out: dict[str, SiUnit] = {}
    for u in unit_defs:
        b = getattr(u, "baseUnit", None)
        if u.name and b is not None:
            out[u.name] = SiUnit(tuple(float(getattr(b, k)) for k in BASES), float(b.factor), float(b.offset))
    return out


def resolve(name: str | None, defs: Mapping[str, SiUnit] | None = None) -> SiUnit | None:
    """The unit named `name`: the FMU's own definition first, else the parser; None if unknown."""
    if not name:
        return None
    if defs and name in defs:
        return defs[name]
    return parse(name)


@dataclass(frozen=True)
class UnitMatch:
    """How a value in unit `a` relates to unit `b`.

    kind: `same` (or a side has no unit), `factor` (b = a * factor), `offset` (affine, e.g. degC
    and K), `mismatch` (different dimensions), `unknown` (a spelling neither defined nor parsed).
    """

    kind: str
    factor: float = 1.0
    detail: str = ""

    @property
    def ok(self) -> bool:
        return self.kind == "same"


def compare(a: str | None, b: str | None, defs_a: Mapping[str, SiUnit] | None = None,
            defs_b: Mapping[str, SiUnit] | None = None) -> UnitMatch:
    """Compare unit `a` (with its FMU's definitions) with unit `b` (with its own)."""
    if not a or not b:
        return UnitMatch("same")
    ua, ub = resolve(a, defs_a), resolve(b, defs_b)
    if a == b and (ua is None or ub is None or ua == ub):
        return UnitMatch("same")
    if ua is None or ub is None:
        which = a if ua is None else b
        detail = f"unit '{which}' is neither in the FMU's UnitDefinitions nor a known spelling"
        return UnitMatch("unknown", detail=detail)
    if not all(math.isclose(x, y, abs_tol=1e-12) for x, y in zip(ua.exponents, ub.exponents, strict=True)):
        return UnitMatch("mismatch", detail=f"'{a}' is {ua.describe()}, '{b}' is {ub.describe()}")
    if not math.isclose(ua.offset, ub.offset, rel_tol=1e-12, abs_tol=1e-12):
        return UnitMatch("offset", detail=f"'{a}' and '{b}' differ by an offset ({ua.describe()} vs {ub.describe()})")
    factor = ua.factor / ub.factor
    if math.isclose(factor, 1.0, rel_tol=1e-12):
        return UnitMatch("same")
    return UnitMatch("factor", factor=factor, detail=f"1 {a} = {factor:.12g} {b}")
