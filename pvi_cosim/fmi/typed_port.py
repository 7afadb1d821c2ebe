"""Batched, typed value access to one FMU instance (FMI 2.0 and 3.0), for the master's typed loop.

A `TypedPort` holds a set of variables of one instance grouped by FMI type; each group has its
value references and one preallocated ctypes buffer, and its raw set/get function with the
arguments prepared once (as `RealPort.call_args` does for the Real-only fast path). `set()` writes
every group's buffer into the FMU, `get()` reads the FMU into the buffers; `slot(name)` gives the
memoryview and index where a variable's value lives, for the copies and the recorder.
"""

from __future__ import annotations

import ctypes
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from pvi_cosim.fmi.types import FmiType

#: struct format of each C type, for memoryviews on the buffers
FORMATS: dict[Any, str] = {
    ctypes.c_double: "d", ctypes.c_float: "f", ctypes.c_int8: "b", ctypes.c_uint8: "B",
    ctypes.c_int16: "h", ctypes.c_uint16: "H", ctypes.c_int32: "i", ctypes.c_uint32: "I",
    ctypes.c_int64: "q", ctypes.c_uint64: "Q", ctypes.c_bool: "?", ctypes.c_int: "i",
}


def view(buf: ctypes.Array, fmt: str) -> memoryview:
    """A 1-D memoryview of `buf`'s items with struct format `fmt` (same memory)."""
    return memoryview(buf).cast("B").cast(fmt)


@dataclass
class Group:
    """The port's variables of one FMI type."""

    type: FmiType
    names: list[str]
    vrs: ctypes.Array
    values: ctypes.Array
    fmt: str
    view: memoryview
    set_fn: Any
    get_fn: Any
    args: tuple

    @property
    def setter(self) -> str:
        return f"fmi{self.type.version[0]}Set{self.type.access}"

    @property
    def getter(self) -> str:
        return f"fmi{self.type.version[0]}Get{self.type.access}"


class TypedPort:
    """Variables of one instance by type. `functions`: fmpy's resolved C functions by name;
    `raw` turns one into the GIL-keeping prototype the hot loops call (fmi.fmu._raw)."""

    def __init__(self, version: str, c_obj: ctypes.c_void_p, functions: dict[str, Any],
                 variables: Sequence[tuple[str, int, FmiType, int]], raw: Callable[[Any], Any]) -> None:
        self.names = [v[0] for v in variables]
        by_type: dict[str, list[tuple[str, int, FmiType, int]]] = {}
        for v in variables:
            by_type.setdefault(v[2].name, []).append(v)
        self.groups: list[Group] = []
        self._where: dict[str, tuple[Group, int]] = {}
        self._width: dict[str, int] = {}
        prefix = "fmi2" if version == "2.0" else "fmi3"
        for items in by_type.values():
            t = items[0][2]
            # An FMI 3.0 array takes `size` consecutive slots: nValues counts the elements, nvr the variables.
            n_values = sum(size for *_, size in items)
            vrs = (ctypes.c_uint32 * len(items))(*[vr for _, vr, _, _ in items])
            values = (t.ctype * n_values)()
            fmt = FORMATS[t.ctype]
            nvr = ctypes.c_size_t(len(items))
            args = (c_obj, vrs, nvr, values) if version == "2.0" else \
                (c_obj, vrs, nvr, values, ctypes.c_size_t(n_values))
            group = Group(t, [name for name, *_ in items], vrs, values, fmt, view(values, fmt),
                          raw(functions[f"{prefix}Set{t.access}"]), raw(functions[f"{prefix}Get{t.access}"]), args)
            self.groups.append(group)
            at = 0
            for name, _, _, size in items:
                self._where[name] = (group, at)
                self._width[name] = size
                at += size

    @property
    def size(self) -> int:
        return len(self.names)

    def slot(self, name: str) -> tuple[memoryview, int, FmiType]:
        group, i = self._where[name]
        return group.view, i, group.type

    def width(self, name: str) -> int:
        """Slots the variable takes from its `slot` index: 1, or an array's number of elements."""
        return self._width[name]

    def value(self, name: str) -> Any:
        v, i, _ = self.slot(name)
        return v[i]

    def set(self) -> tuple[str, int] | None:
        """Write every group into the FMU; (function, status) of the first call worse than warning."""
        for g in self.groups:
            status = g.set_fn(*g.args)
            if status > 1:
                return g.setter, status
        return None

    def get(self) -> tuple[str, int] | None:
        """Read every group from the FMU; (function, status) of the first call worse than warning."""
        for g in self.groups:
            status = g.get_fn(*g.args)
            if status > 1:
                return g.getter, status
        return None
