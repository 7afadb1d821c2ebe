"""Every output of our FMUs declares its `dependencies` (issue #24): empty, because each computes its
outputs in doStep. Checked against the FMUs' behaviour, not only their XML: setting every input to a
new value without a doStep must leave every output as it was."""

from __future__ import annotations

import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import pytest
from fmpy.validation import validate_fmu

from pvi_cosim.fmi.checks import fmu_info
from pvi_cosim.fmi.fmu import FmuInstance
from pvi_cosim.toolchain import build, native


def _ours() -> dict[str, Path]:
    fmus = dict(build.build_all())
    fmus.update({f"native {k}": v for k, v in native.build_native().items()})
    fmus.update({f"native fmi3 {k}": v for k, v in native.build_native(fmi=3).items()})
    return fmus


@pytest.fixture(scope="module")
def ours() -> dict[str, Path]:
    return _ours()


def _declared(fmu: Path) -> tuple[str, list[str | None]]:
    with zipfile.ZipFile(fmu) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    if root.get("fmiVersion") == "2.0":
        return "2.0", [u.get("dependencies") for u in root.findall("ModelStructure/Outputs/Unknown")]
    return "3.0", [u.get("dependencies") for u in root.findall("ModelStructure/Output")]


def test_every_output_declares_no_direct_feedthrough(ours: dict[str, Path]) -> None:
    assert len(ours) >= 7  # 4 pythonfmu + 2 native FMI 2.0 + 2 native FMI 3.0 at least
    for name, fmu in ours.items():
        version, deps = _declared(fmu)
        assert deps, f"{name}: no outputs in ModelStructure"
        assert deps == [""] * len(deps), f"{name} (FMI {version}): dependencies {deps}"
        assert validate_fmu(str(fmu)) == [], name


def test_outputs_do_not_move_when_inputs_are_set_without_a_step(ours: dict[str, Path]) -> None:
    for name, fmu in ours.items():
        info = fmu_info(fmu)
        if info.version != "2.0":
            continue  # the same C code as the FMI 2.0 build
        ins = [v.name for v in info.variables.values() if v.causality == "input" and v.type == "Real"]
        outs = [v.name for v in info.variables.values() if v.causality == "output" and v.type == "Real"]
        with FmuInstance(info, "probe", logging_on=False) as inst:
            inst.initialize(0.0, 1.0, {})
            inst.do_step(0.0, 1e-3)
            before = inst.get_reals(outs)
            # Values far from any operating point: an output that read one would change.
            inst.set_values({n: 0.37 + 0.11 * i for i, n in enumerate(ins)})
            after = inst.get_reals(outs)
        assert before == after, f"{name}: an output changed with its inputs and no doStep"
