"""The C test FMUs themselves (tests/fmus/c): valid, and behaving as designed under fmpy."""

from __future__ import annotations

from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy.validation import validate_fmu

SHIPPED = ["Feedthrough2", "Counter2", "Event2", "Terminate2", "Feedthrough3", "Counter3", "Event3",
           "Clocked3", "Terminate3", "Array3", "Misbehave2", "Crash2", "Once2"]


@pytest.mark.parametrize("name", SHIPPED)
def test_fmpy_validate_is_clean(c_fmus: dict[str, Path], name: str) -> None:
    assert validate_fmu(str(c_fmus[name])) == []


@pytest.mark.parametrize("name", ["Counter2", "Counter3"])
def test_counter_counts_steps(c_fmus: dict[str, Path], name: str) -> None:
    r = fmpy.simulate_fmu(str(c_fmus[name]), stop_time=1.0, output_interval=0.1,
                          start_values={"increment": 3})
    assert r["count"].tolist() == [3 * k for k in range(11)]
    assert r["count"].dtype.kind == "i"


@pytest.mark.parametrize("name", ["Event2", "Event3"])
def test_event_fires_at_its_time(c_fmus: dict[str, Path], name: str) -> None:
    r = fmpy.simulate_fmu(str(c_fmus[name]), stop_time=1.0, output_interval=0.1,
                          start_values={"t_event": 0.3})
    # 3 * 0.1 == 0.30000000000000004 > 0.3: fmpy's time grid reaches the event at the 4th step.
    first = int(np.argmax(r["fired"]))
    assert r["time"][first] >= 0.3 and r["time"][first - 1] < 0.3
    assert r["y"][first:].min() == 1.0 and r["y"][:first].max() == 0.0


def _inputs(names: list[str], dtypes: list[str], values: list[list[object]]) -> np.ndarray:
    dt = np.dtype([("time", "f8"), *zip(names, dtypes, strict=True)])
    rows = [(0.1 * k, *vals) for k, vals in enumerate(values)]
    return np.array(rows, dtype=dt)


def test_feedthrough2_passes_every_type(c_fmus: dict[str, Path]) -> None:
    inp = _inputs(["real_in", "int_in", "bool_in", "enum_in"], ["f8", "i4", "?", "i4"],
                  [[1.5, 7, True, 3], [2.5, -4, False, 2], [2.5, -4, False, 2]])
    r = fmpy.simulate_fmu(str(c_fmus["Feedthrough2"]), stop_time=0.2, output_interval=0.1, input=inp,
                          start_values={"p_string": "hello", "p_int": 9, "p_bool": True, "p_enum": 3})
    # fmpy applies inputs at t, steps, then records at t + h: the row at t + h shows the input at t.
    assert r["int_out"].tolist() == [7, 7, -4]
    assert r["bool_out"].tolist() == [True, True, False]
    assert r["enum_out"].tolist() == [3, 3, 2]
    assert r["string_len"][0] == 5 and r["echo_int"][0] == 9 and r["echo_enum"][0] == 3
    assert bool(r["echo_bool"][0])


def test_feedthrough3_passes_every_type(c_fmus: dict[str, Path]) -> None:
    names = ["f32_in", "f64_in", "i8_in", "u8_in", "i16_in", "u16_in", "i32_in", "u32_in",
             "i64_in", "u64_in", "bool_in", "enum_in"]
    first = [0.25, 1.5, -128, 255, -32768, 65535, -2**31, 2**32 - 1, -2**63, 2**64 - 1, True, 3]
    dtypes = ["f4", "f8", "i1", "u1", "i2", "u2", "i4", "u4", "i8", "u8", "?", "i8"]
    inp = _inputs(names, dtypes, [first, first])
    r = fmpy.simulate_fmu(str(c_fmus["Feedthrough3"]), stop_time=0.1, output_interval=0.1, input=inp,
                          start_values={"p_string": "hello"})
    for name, value in zip(names, first, strict=True):
        assert r[name.replace("_in", "_out")][-1] == value, name
    assert r["string_len"][0] == 5
    assert r["binary_len"][0] == 3 and r["binary_sum"][0] == 10 + 11 + 12
