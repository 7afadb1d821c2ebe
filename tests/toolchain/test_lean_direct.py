"""The lean export layer's direct path: a repeated batch of plain Real attributes is moved in C, with
no Python call, and follows the slave when its fast tables change (toolchain/lean/pvilean.c,
fmus/common/fast_reals.py)."""

from __future__ import annotations

import gc
import sys

import pytest

from pvi_cosim.fmi.checks import fmu_info
from pvi_cosim.fmi.fmu import FmuInstance
from pvi_cosim.toolchain import lean
from pvi_cosim.toolchain.build import builtin_path

pytestmark = pytest.mark.skipif(lean.unavailable_reason() is not None or lean.layer() != "lean",
                                reason="the lean layer is not built here")


def _python_calls(fn) -> list[str]:  # noqa: ANN001
    """The Python functions of the FMU (its resources folder) that `fn` calls."""
    calls: list[str] = []

    def hook(frame, event, arg) -> None:  # noqa: ANN001
        if event == "call" and "/resources/" in frame.f_code.co_filename:
            calls.append(frame.f_code.co_name)

    sys.setprofile(hook)
    try:
        fn()
    finally:
        sys.setprofile(None)
    return calls


def test_repeated_batches_skip_python_and_follow_the_slave():
    # a name of its own: other tests' slaves may still be alive in this interpreter
    with FmuInstance(fmu_info(builtin_path("PviPlant")), "plant_direct_test") as plant:
        plant.initialize(0.0, None, {})
        slave = next(o for o in gc.get_objects()
                     if type(o).__name__ == "PviPlant" and getattr(o, "instance_name", None) == "plant_direct_test")
        inputs = plant.port(["V_valve", "x_base", "F_d"])
        outputs = plant.port(["a_p", "x_p", "acc_sensor"])
        inputs.values[:3] = [1.25, -3e-4, 17.5]
        for _ in range(2):  # the layer plans a batch the second time it comes
            plant.set_real(inputs)
            plant.get_real(outputs)
        inputs.values[:3] = [2.5, 1e-5, -40.0]
        assert _python_calls(lambda: plant.set_real(inputs)) == []
        assert (slave.V_valve, slave.x_base, slave.F_d) == (2.5, 1e-5, -40.0)
        plant.do_step(0.0, 1e-3)
        assert _python_calls(lambda: plant.get_real(outputs)) == []
        model = slave.model
        assert list(outputs.values[:3]) == [model.a_p, model.x_p, model.acc_sensor]
        # the slave re-registers F_d onto another attribute: the layer must notice and use the new one
        slave.F_d_shadow = 0.0
        slave.fast_set(plant.info.variable("F_d").vr, slave, "F_d_shadow")
        inputs.values[:3] = [3.0, 2e-5, 99.0]
        plant.set_real(inputs)
        assert (slave.V_valve, slave.F_d_shadow, slave.F_d) == (3.0, 99.0, -40.0)


def test_a_batch_with_a_side_effect_goes_through_python():
    # parameters are not in the fast tables (their setters reconfigure the model): never direct
    with FmuInstance(fmu_info(builtin_path("PviPlant")), "plant") as plant:
        plant.initialize(0.0, None, {})
        port = plant.port(["m_p"])
        port.values[0] = 90.0
        for _ in range(3):
            plant.set_real(port)
        assert "set_real" in _python_calls(lambda: plant.set_real(port))
