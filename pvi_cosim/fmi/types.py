"""The FMI 2.0 and 3.0 variable types: C representation, value checks and the connection rules.

One table for both versions: FMI 2.0's Real, Integer, Boolean, String and Enumeration, FMI 3.0's
Float32/64, Int8...UInt64, Boolean, String, Binary, Enumeration and Clock. A value given by a user
(a parameter, `--set`) is checked against its variable's type by `coerce`; a connection between two
types is allowed or refused by `connection_rule`, which also returns the conversion to apply.
"""

from __future__ import annotations

import ctypes
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from pvi_cosim.core.errors import SimulationError


@dataclass(frozen=True)
class FmiType:
    """One FMI type of one FMI version.

    kind: "float", "int", "bool", "string", "binary" or "clock"; `access` is the name in the
    set/get function (fmi2SetReal, fmi3SetInt64, ...); `dtype` how a recorded column is stored.
    """

    name: str
    version: str
    kind: str
    ctype: Any
    access: str
    dtype: Any = None
    low: int | float = -math.inf
    high: int | float = math.inf

    @property
    def recordable(self) -> bool:
        return self.kind in ("float", "int", "bool")


def _int(name: str, version: str, ctype: Any, bits: int, signed: bool, access: str | None = None) -> FmiType:
    low, high = (-(2 ** (bits - 1)), 2 ** (bits - 1) - 1) if signed else (0, 2**bits - 1)
    dtype = np.uint64 if (not signed and bits == 64) else np.int64
    return FmiType(name, version, "int", ctype, access or name, dtype, low, high)


_F32_MAX = float(np.finfo(np.float32).max)
TYPES: dict[tuple[str, str], FmiType] = {
    ("2.0", "Real"): FmiType("Real", "2.0", "float", ctypes.c_double, "Real", np.float64),
    ("2.0", "Integer"): _int("Integer", "2.0", ctypes.c_int32, 32, True),
    ("2.0", "Enumeration"): _int("Enumeration", "2.0", ctypes.c_int32, 32, True, "Integer"),
    ("2.0", "Boolean"): FmiType("Boolean", "2.0", "bool", ctypes.c_int, "Boolean", np.int8, 0, 1),
    ("2.0", "String"): FmiType("String", "2.0", "string", ctypes.c_char_p, "String"),
    ("3.0", "Float64"): FmiType("Float64", "3.0", "float", ctypes.c_double, "Float64", np.float64),
    ("3.0", "Float32"): FmiType("Float32", "3.0", "float", ctypes.c_float, "Float32", np.float64,
                                -_F32_MAX, _F32_MAX),
    ("3.0", "Int8"): _int("Int8", "3.0", ctypes.c_int8, 8, True),
    ("3.0", "UInt8"): _int("UInt8", "3.0", ctypes.c_uint8, 8, False),
    ("3.0", "Int16"): _int("Int16", "3.0", ctypes.c_int16, 16, True),
    ("3.0", "UInt16"): _int("UInt16", "3.0", ctypes.c_uint16, 16, False),
    ("3.0", "Int32"): _int("Int32", "3.0", ctypes.c_int32, 32, True),
    ("3.0", "UInt32"): _int("UInt32", "3.0", ctypes.c_uint32, 32, False),
    ("3.0", "Int64"): _int("Int64", "3.0", ctypes.c_int64, 64, True),
    ("3.0", "UInt64"): _int("UInt64", "3.0", ctypes.c_uint64, 64, False),
    ("3.0", "Enumeration"): _int("Enumeration", "3.0", ctypes.c_int64, 64, True, "Int64"),
    ("3.0", "Boolean"): FmiType("Boolean", "3.0", "bool", ctypes.c_bool, "Boolean", np.int8, 0, 1),
    ("3.0", "String"): FmiType("String", "3.0", "string", ctypes.c_char_p, "String"),
    ("3.0", "Binary"): FmiType("Binary", "3.0", "binary", ctypes.c_void_p, "Binary"),
    ("3.0", "Clock"): FmiType("Clock", "3.0", "clock", ctypes.c_bool, "Clock"),
}

#: Conversions a connection may ask for with `convert:`.
CONVERSIONS = ("round", "real")


def fmi_type(version: str, name: str) -> FmiType:
    """The type `name` of FMI `version` ("2.0" or "3.0"); KeyError for an unknown pair."""
    return TYPES[(version, name)]


def coerce(t: FmiType, value: Any, items: Sequence[tuple[str, int]] = ()) -> Any:
    """`value` as a Python value of type `t`; ValueError saying why it does not fit.

    `items` are an Enumeration's (name, value) pairs: an item may be given by its name.
    """
    if t.kind == "float":
        if isinstance(value, bool) or not isinstance(value, int | float | str):
            raise ValueError(f"{value!r} is not a finite {t.name} value")
        try:
            out = float(value)
        except ValueError:
            raise ValueError(f"{value!r} is not a finite {t.name} value") from None
        if not math.isfinite(out) or not t.low <= out <= t.high:
            raise ValueError(f"{value!r} is not a finite {t.name} value")
        return out
    if t.kind == "int":
        if isinstance(value, str) and items:
            named = dict(items)
            if value in named:
                return int(named[value])
            raise ValueError(f"{value!r} is not an item of the enumeration ({', '.join(named)})")
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ValueError(f"{value!r} is not an integer ({t.name})")
        if isinstance(value, float) and not (math.isfinite(value) and value == int(value)):
            raise ValueError(f"{value!r} is not an integer ({t.name})")
        if not t.low <= int(value) <= t.high:
            raise ValueError(f"{value!r} does not fit {t.name} ({t.low}..{t.high})")
        return int(value)
    if t.kind == "bool":
        if not isinstance(value, bool):
            raise ValueError(f"{value!r} is not a Boolean (true or false)")
        return value
    if t.kind == "string":
        return str(value)
    if t.kind == "binary":
        if isinstance(value, bytes):
            return value
        try:
            return bytes.fromhex(str(value))
        except ValueError:
            raise ValueError(f"{value!r} is not hexadecimal bytes for a Binary (e.g. 0a1bff)") from None
    raise ValueError(f"a {t.name} variable cannot be set by pvi-cosim (clocks need event mode)")


Converter = Callable[[Any], Any]


def _rounder(t: FmiType, where: str) -> Converter:
    low, high = t.low, t.high

    def convert(x: float) -> Any:
        if not math.isfinite(x):
            raise SimulationError(f"{where}: convert: round got {x}", component=where.split(".")[0])
        n = int(math.copysign(math.floor(abs(x) + 0.5), x))  # half away from zero
        if t.kind == "bool":
            return n != 0
        if not low <= n <= high:
            raise SimulationError(f"{where}: convert: round gives {n}, outside {t.name} ({low}..{high})",
                                  component=where.split(".")[0])
        return n

    return convert


def _checked_int(t: FmiType, where: str) -> Converter:
    def convert(n: int) -> int:
        if not t.low <= n <= t.high:
            raise SimulationError(f"{where}: {n} does not fit {t.name} ({t.low}..{t.high})",
                                  component=where.split(".")[0])
        return n

    return convert


def connection_rule(src: FmiType, dst: FmiType, convert: str | None, scale: float | None,
                    where: str) -> Converter | None:
    """The conversion a connection `src -> dst` applies (None: copy the value as it is).

    Allowed: the same type (FMI 2.0 Real = FMI 3.0 Float64, Integer = Int32); Integer and
    Enumeration either way; Float32 and Float64 either way; an integer type into a wider one.
    With `convert: round` a float drives an integer or Boolean input (rounded half away from
    zero; Boolean: true when the rounded value is not 0); with `convert: real` an integer or
    Boolean drives a float input. `scale` multiplies a float source first. Anything else raises
    ValueError with the reason (the caller adds file and key).
    """
    for t in (src, dst):
        if t.kind in ("string", "binary", "clock"):
            raise ValueError(f"{t.name} variables cannot be connected (strings and binaries are parameters only)")
    if convert is not None and convert not in CONVERSIONS:
        raise ValueError(f"convert: {convert!r} is not one of {', '.join(CONVERSIONS)}")
    if scale is not None and src.kind != "float":
        raise ValueError(f"scale: needs a float source, {src.name} is not one")
    scaled: Converter | None = None if scale is None else (lambda x, s=scale: x * s)
    if src.kind == "float" and dst.kind == "float":
        if convert is not None:
            raise ValueError(f"convert: {convert} is not needed between {src.name} and {dst.name}")
        return scaled
    if src.kind == "float" and dst.kind in ("int", "bool"):
        if convert != "round":
            raise ValueError(f"a {src.name} output drives the {dst.name} input only with an explicit "
                             "conversion: add `convert: round` to the connection")
        rounder = _rounder(dst, where)
        return rounder if scaled is None else (lambda x: rounder(scaled(x)))  # type: ignore[misc]
    if dst.kind == "float":
        if convert != "real":
            raise ValueError(f"a {src.name} output drives the {dst.name} input only with an explicit "
                             "conversion: add `convert: real` to the connection")
        return float
    if convert is not None:
        raise ValueError(f"convert: {convert} does not apply from {src.name} to {dst.name}")
    if src.kind != dst.kind:
        raise ValueError(f"{src.name} and {dst.name} cannot be connected")
    if src.kind == "bool":
        return None
    if dst.low <= src.low and src.high <= dst.high:
        return None
    if "Enumeration" in (src.name, dst.name) and {src.name, dst.name} <= {"Enumeration", "Integer", "Int32", "Int64"}:
        return _checked_int(dst, where)  # an FMI 3.0 Enumeration is an Int64: check each value fits
    raise ValueError(f"{src.name} values may not fit {dst.name} ({dst.low}..{dst.high}); "
                     "connect to a wider integer input")
