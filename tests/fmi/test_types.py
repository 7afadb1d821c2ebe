"""FMI 2.0 / 3.0 types: value checks and connection rules (pvi_cosim.fmi_types)."""

from __future__ import annotations

import pytest

from pvi_cosim.core.errors import SimulationError
from pvi_cosim.fmi.types import coerce, connection_rule, fmi_type


def t2(name: str):  # noqa: ANN201
    return fmi_type("2.0", name)


def t3(name: str):  # noqa: ANN201
    return fmi_type("3.0", name)


@pytest.mark.parametrize(("t", "value", "out"), [
    (t2("Real"), 1, 1.0), (t2("Real"), "1e-3", 1e-3), (t2("Integer"), 3.0, 3), (t2("Boolean"), True, True),
    (t2("String"), 12, "12"), (t3("UInt64"), 2**64 - 1, 2**64 - 1), (t3("Int8"), -128, -128),
    (t3("Binary"), "0a0b", b"\x0a\x0b"), (t3("Float32"), 0.5, 0.5),
])
def test_values_that_fit(t, value, out) -> None:  # noqa: ANN001
    assert coerce(t, value) == out


@pytest.mark.parametrize(("t", "value", "message"), [
    (t2("Real"), True, "is not a finite Real"), (t2("Real"), float("nan"), "is not a finite Real"),
    (t2("Integer"), 2**31, "does not fit Integer (-2147483648..2147483647)"), (t2("Integer"), 1.5, "not an integer"),
    (t3("UInt8"), -1, "does not fit UInt8 (0..255)"), (t2("Boolean"), 1, "is not a Boolean"),
    (t3("Binary"), "xyz", "not hexadecimal"), (t3("Float32"), 1e39, "not a finite Float32"),
    (t3("Clock"), True, "clocks need event mode"),
])
def test_values_that_do_not_fit(t, value, message: str) -> None:  # noqa: ANN001
    with pytest.raises(ValueError) as err:
        coerce(t, value)
    assert message in str(err.value)


def test_enumeration_by_item_name() -> None:
    items = [("off", 1), ("high", 3)]
    assert coerce(t2("Enumeration"), "high", items) == 3
    with pytest.raises(ValueError, match=r"'mid' is not an item of the enumeration \(off, high\)"):
        coerce(t3("Enumeration"), "mid", items)


@pytest.mark.parametrize(("src", "dst"), [
    (t2("Real"), t3("Float64")), (t3("Float32"), t2("Real")), (t2("Real"), t3("Float32")),
    (t2("Integer"), t2("Enumeration")), (t3("Int32"), t3("Enumeration")), (t3("Int8"), t3("Int64")),
    (t3("UInt16"), t3("Int32")), (t2("Boolean"), t3("Boolean")), (t2("Integer"), t3("Int32")),
])
def test_allowed_connections_copy_as_is(src, dst) -> None:  # noqa: ANN001
    assert connection_rule(src, dst, None, None, "b.x") is None


@pytest.mark.parametrize(("src", "dst", "convert", "message"), [
    (t2("Real"), t2("Integer"), None, "add `convert: round`"),
    (t2("Real"), t2("Boolean"), None, "add `convert: round`"),
    (t2("Integer"), t2("Real"), None, "add `convert: real`"),
    (t3("Int32"), t3("Int8"), None, "Int32 values may not fit Int8"),
    (t3("Int8"), t3("UInt8"), None, "Int8 values may not fit UInt8"),
    (t2("Boolean"), t2("Integer"), None, "Boolean and Integer cannot be connected"),
    (t2("String"), t2("String"), None, "String variables cannot be connected"),
    (t2("Real"), t2("Real"), "round", "convert: round is not needed"),
    (t2("Real"), t2("Integer"), "floor", "convert: 'floor' is not one of round, real"),
])
def test_refused_connections_say_why(src, dst, convert, message: str) -> None:  # noqa: ANN001
    with pytest.raises(ValueError) as err:
        connection_rule(src, dst, convert, None, "b.x")
    assert message in str(err.value)


def test_round_and_scale_conversions() -> None:
    to_int = connection_rule(t2("Real"), t3("Int8"), "round", None, "b.n")
    assert [to_int(x) for x in (2.5, -2.5, 0.49, 127.4)] == [3, -3, 0, 127]
    with pytest.raises(SimulationError, match=r"b.n: convert: round gives 128, outside Int8 \(-128..127\)"):
        to_int(127.5)
    to_bool = connection_rule(t2("Real"), t2("Boolean"), "round", None, "b.on")
    assert [to_bool(x) for x in (0.2, 0.6, -0.7)] == [False, True, True]
    scaled = connection_rule(t2("Real"), t2("Real"), None, 1e-3, "b.x")
    assert scaled(250.0) == 0.25
    assert connection_rule(t2("Integer"), t2("Real"), "real", None, "b.x")(3) == 3.0
    with pytest.raises(ValueError, match="scale: needs a float source"):
        connection_rule(t2("Integer"), t2("Real"), "real", 2.0, "b.x")


def test_enumeration_into_a_narrower_integer_checks_each_value() -> None:
    conv = connection_rule(t3("Enumeration"), t2("Integer"), None, None, "b.n")
    assert conv(3) == 3
    with pytest.raises(SimulationError, match=r"b.n: 2147483648 does not fit Integer"):
        conv(2**31)
    assert connection_rule(t2("Enumeration"), t3("Enumeration"), None, None, "b.n") is None
