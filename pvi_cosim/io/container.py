"""Pack one case's closed loop into a single FMI 2.0 co-simulation FMU (`pvi-cosim export-fmu`).

Built with fmpy's container FMU (fmpy.container_fmu): the FMUs of the case go to resources/, the
container's native runtime instantiates them in the host's process and steps them Jacobi-style (all
components step on the outputs of the previous communication point), so the container reproduces
our master's `jacobi` algorithm, not the `sampled` one. Interface of the container:
- inputs F_d, x_base, v_base, a_base: the disturbance signals the scenario routes, each mapped to
  every FMU input the signal drives;
- outputs: the payload signals (a_p, v_p, x_p, acc_sensor of the plant, V_valve of the controller)
  and the scenario's other recorded outputs; named by the variable name, or component.variable when
  two components share it;
- parameters: every parameter of every component as `component.variable`, with the case's values as
  start values (the FMUs' own start values otherwise).
The components are pythonfmu FMUs: they need a Python host (fmpy, libcosimpy) or the C-host patch
(docs/fmu-hosts.md) to run inside the container in other tools.

fmpy 0.3.32 pitfalls handled here: the runtime reserves value reference 0 for an `independent`
time variable that comes first, container variables map to runtime variables in order, and FMI 2
connections must be typed Float64 (the runtime rejects the model-description type Real).
"""

from __future__ import annotations

import tempfile
import uuid
from pathlib import Path
from typing import Any

import numpy as np
from fmpy.container_fmu.config import Component as CComponent
from fmpy.container_fmu.config import Configuration
from fmpy.container_fmu.config import Connection as CConnection
from fmpy.model_description import (
    CoSimulation,
    DefaultExperiment,
    ModelDescription,
    ModelVariable,
    Unknown,
    read_model_description,
)

from pvi_cosim.core.errors import BadInput
from pvi_cosim.core.system import VarRef
from pvi_cosim.fmi.checks import fmu_info
from pvi_cosim.fmi.fmu import FmuInstance
from pvi_cosim.io.atomic import check_target, copy_file
from pvi_cosim.io.ssp_export import SIGNAL_CONNECTORS, _fmt, _typed, check_exportable
from pvi_cosim.scenario.prepare import prepare
from pvi_cosim.scenario.schema import Scenario

#: The payload signals every closed-loop FMU offers when its FMUs have them.
PAYLOAD_OUTPUTS = ("plant.a_p", "plant.v_p", "plant.x_p", "plant.acc_sensor", "controller.V_valve")
_RUNTIME_TYPES = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}


def _copy_var(v: ModelVariable, **changes: Any) -> ModelVariable:
    fields = dict(name=v.name, type=v.type, causality=v.causality, variability=v.variability,
                  initial=v.initial, start=v.start, unit=v.unit, description=v.description)
    fields.update(changes)
    return ModelVariable(**fields)


def _runtime_var(v: ModelVariable) -> ModelVariable:
    """The component variable as the container runtime wants to see it (Float64, not Real)."""
    out = _copy_var(v, type=_RUNTIME_TYPES.get(v.type, v.type))
    out.valueReference = v.valueReference
    return out


def _instantiated_reals(fmu: Path, name: str, names: list[str]) -> dict[str, float]:
    """The Real parameters' values in a freshly instantiated FMU.

    The container sets every parameter from its start value, so the start must be the FMU's own
    value to the last bit; pythonfmu writes start values rounded to 16 digits (10/9.80665 becomes
    1.019716212977928), which would move the result by an ulp.
    """
    if not names:
        return {}
    with FmuInstance(fmu_info(fmu), name, logging_on=False) as inst:
        return dict(zip(names, inst.get_reals(names), strict=True))


def output_names(refs: list[VarRef]) -> dict[VarRef, str]:
    """Container output name of each component output: the bare variable name unless it repeats."""
    bare = [r.variable for r in refs]
    return {r: r.variable if bare.count(r.variable) == 1 else str(r) for r in refs}


def container_configuration(scenario: Scenario, case: str) -> Configuration:
    """The fmpy container Configuration of `case` (components, connections, container interface)."""
    system = prepare(scenario, [case])[case]
    check_exportable(scenario, system, "export-fmu")
    exp = scenario.model.experiment
    mds = {c.name: read_model_description(str(c.fmu), validate=False) for c in system.components}
    comps = {c.name: CComponent(name=c.name, filename=Path(c.fmu), modelDescription=mds[c.name])
             for c in system.components}
    stems = [Path(c.fmu).stem for c in system.components]
    if len(set(stems)) != len(stems):
        # fmpy unpacks each component into resources/<file stem>: two instances of one file would share it.
        raise BadInput(f"{scenario.where}: export-fmu: components share an FMU file name ({', '.join(stems)}); "
                       "the container needs one FMU file per component")
    cvars = {name: {v.name: v for v in md.modelVariables} for name, md in mds.items()}

    def var(ref: VarRef) -> ModelVariable:
        return cvars[ref.component][ref.variable]

    time = ModelVariable(name="time", type="Real", causality="independent", variability="continuous",
                         description="simulation time")
    model_vars: list[ModelVariable] = [time]
    mappings: dict[ModelVariable, list[tuple[CComponent, ModelVariable]]] = {}
    units: set[str] = set()

    def add(v: ModelVariable, targets: list[VarRef]) -> None:
        model_vars.append(v)
        mappings[v] = [(comps[r.component], _runtime_var(var(r))) for r in targets]
        if v.unit:
            units.add(v.unit)

    for signal, refs in system.inputs.items():
        first = var(refs[0])
        add(ModelVariable(name=SIGNAL_CONNECTORS[signal], type="Real", causality="input", variability="continuous",
                          start="0.0", unit=first.unit, description=f"disturbance: {signal}"), refs)
    wanted = [VarRef.parse(r) for r in PAYLOAD_OUTPUTS]
    wanted += [VarRef.parse(r) for r in scenario.model.record.variables if VarRef.parse(r) not in wanted]
    outs = [r for r in wanted if r.component in cvars and r.variable in cvars[r.component]
            and var(r).causality == "output" and var(r).type == "Real"]
    outputs: list[ModelVariable] = []
    for ref, name in output_names(outs).items():
        v = var(ref)
        ov = ModelVariable(name=name, type="Real", causality="output", variability="continuous",
                           initial="calculated", unit=v.unit, description=f"{ref}: {v.description or ''}".strip())
        add(ov, [ref])
        outputs.append(ov)
    for comp in system.components:
        params = [v for v in mds[comp.name].modelVariables
                  if v.causality == "parameter" and v.type in _RUNTIME_TYPES]
        actual = _instantiated_reals(comp.fmu, comp.name, [v.name for v in params if v.type == "Real"])
        for v in params:
            start = comp.parameters.get(v.name, actual.get(v.name, v.start))
            # The runtime parses start values from strings (a JSON number is refused).
            pv = _copy_var(v, name=f"{comp.name}.{v.name}",
                           start=_fmt(_typed(v.type, start)) if start is not None else None)
            add(pv, [VarRef(comp.name, v.name)])

    unit_defs, seen = [], set()
    for md in mds.values():
        for u in md.unitDefinitions:
            if u.name in units and u.name not in seen:
                unit_defs.append(u)
                seen.add(u.name)
    md = ModelDescription(
        fmiVersion="2.0", modelName=f"{scenario.name}_{case}", instantiationToken="{" + str(uuid.uuid4()) + "}",
        description=f"pvi-cosim closed loop: scenario {scenario.name}, case {case} (Jacobi coupling inside)",
        generationTool="pvi-cosim (fmpy container_fmu)",
        unitDefinitions=unit_defs,
        defaultExperiment=DefaultExperiment(startTime=repr(exp.start), stopTime=repr(exp.stop),
                                            stepSize=repr(exp.step)),
        coSimulation=CoSimulation(modelIdentifier="container_fmu", fixedInternalStepSize=exp.step),
        modelVariables=model_vars,
    )
    md.outputs = [Unknown(variable=v) for v in outputs]
    md.initialUnknowns = [Unknown(variable=v) for v in outputs]
    connections = [CConnection(comps[c.source.component], [_runtime_var(var(c.source))],
                               comps[c.target.component], [_runtime_var(var(c.target))])
                   for c in system.connections]
    return Configuration(parallelDoStep=False, modelDescription=md, components=list(comps.values()),
                         connections=connections, variableMappings=mappings)


def export_container_fmu(scenario: Scenario, case: str, out: Path) -> Path:
    """Write `case` of `scenario` as one closed-loop FMI 2.0 co-simulation FMU at `out`; returns `out`."""
    from fmpy.container_fmu.cli import create_container_fmu

    out = Path(out)
    check_target(out)  # before any work: a folder or a device there is refused at once
    if case not in scenario.model.cases:
        raise BadInput(f"{scenario.where}: no case {case!r} (cases: {', '.join(scenario.cases)})")
    config = container_configuration(scenario, case)
    with tempfile.TemporaryDirectory(prefix="pvi-container-") as tmp:
        work = Path(tmp) / "unzipped"
        work.mkdir()
        staged = Path(tmp) / "closed_loop.fmu"
        create_container_fmu(config, work, staged)  # fmpy writes by name: into our private folder
        return copy_file(staged, out)


def zoh_input(t: np.ndarray, signals: dict[str, np.ndarray]) -> np.ndarray:
    """fmpy `input=` array that drives the container as our master drives the FMUs: the inputs keep
    their start value 0 through initialization, and signals[name][k] is held over [t_k, t_k+1).

    Every grid time appears twice (value before, value after): fmpy treats that as a discontinuity,
    applies the value before it during initialization and the value after it at the communication
    point. A first row one step before t_0 keeps fmpy from taking its "hold the first value" branch
    at t_0, which would skip the discontinuity there.
    """
    t = np.asarray(t, dtype=float)
    if len(t) < 2:
        raise ValueError("zoh_input needs at least two grid points")
    times = np.concatenate([[t[0] - (t[1] - t[0])], np.repeat(t, 2)[:-1]])
    dtype = [("time", np.float64)] + [(SIGNAL_CONNECTORS[s], np.float64) for s in signals]
    arr = np.zeros(len(times), dtype=dtype)
    arr["time"] = times
    for s, v in signals.items():
        arr[SIGNAL_CONNECTORS[s]] = np.concatenate([[0.0, 0.0], np.repeat(np.asarray(v, dtype=float), 2)[:-2]])
    return arr
