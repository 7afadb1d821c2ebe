"""Tests of the discrete TDC law (fmus/tdc_controller/tdc_law.py) and the TdcController FMU.

The reference sequences below are worked out by hand in the comments; they are not computed by the
code under test.
"""

from __future__ import annotations

import math
import sys
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave
from fmpy.validation import validate_fmu
from scipy.linalg import expm

from pvi_cosim.toolchain.build import build_fmu

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "fmus" / "tdc_controller"))
from tdc_law import TdcLaw, TdcParams  # noqa: E402

# ---------------------------------------------------------------------------------------------
# Hand-computed reference.
#
# S = sensor_sensitivity = 2 V/(m/s2); acc_sensor = S * [0, 1, 1, 0.5, 0]  ->  a = [0, 1, 1, 0.5, 0]
# L = 0.001 s, a_leak = 0 (plain trapezoidal integration), Mbar_p = 0.5, zeta = 1,
# w_n = 100 rad/s (f_n = 100/(2 pi)) -> K_D = 200, K_P = 10000, valve_tau = 0.002 -> tau/L = 2.
#
# v_k = v_{k-1} + 0.0005 (a_k + a_{k-1}),  a_{-1} = a_0, v_{-1} = 0:
#   v = [0, 0.0005, 0.0015, 0.00225, 0.0025]
# jerk_k = (a_k - a_{k-1}) / 0.001:
#   jerk = [0, 1000, 0, -500, -500]
# u_k = 0.5 (-200 a_k - 10000 v_k) = -100 a_k - 5000 v_k:
#   u = [0, -100 - 2.5, -100 - 7.5, -50 - 11.25, 0 - 12.5] = [0, -102.5, -107.5, -61.25, -12.5]
# ---------------------------------------------------------------------------------------------
S = 2.0
ACC = [S * x for x in (0.0, 1.0, 1.0, 0.5, 0.0)]
L = 0.001
BASE = dict(
    Mbar_p=0.5,
    zeta=1.0,
    f_n=100.0 / (2.0 * math.pi),
    a_leak=0.0,
    valve_tau=0.002,
    sensor_sensitivity=S,
    v_limit=1.0e4,
)
A_REF = [0.0, 1.0, 1.0, 0.5, 0.0]
V_REF = [0.0, 0.0005, 0.0015, 0.00225, 0.0025]
JERK_REF = [0.0, 1000.0, 0.0, -500.0, -500.0]
U_REF = [0.0, -102.5, -107.5, -61.25, -12.5]

# jerk_delay = 0: Hhat_k = Vp_{k-1} - 0.5 jerk_k, Vp_k = Hhat_k + u_k
#   k0: Hhat = 0 - 0 = 0;              Vp = 0
#   k1: Hhat = 0 - 500 = -500;         Vp = -500 - 102.5 = -602.5
#   k2: Hhat = -602.5 - 0 = -602.5;    Vp = -602.5 - 107.5 = -710
#   k3: Hhat = -710 + 250 = -460;      Vp = -460 - 61.25 = -521.25
#   k4: Hhat = -521.25 + 250 = -271.25; Vp = -271.25 - 12.5 = -283.75
HHAT_D0 = [0.0, -500.0, -602.5, -460.0, -271.25]
VP_D0 = [0.0, -602.5, -710.0, -521.25, -283.75]
# valve inversion: Vc_k = Vp_k + 2 (Vp_k - Vp_{k-1}) = 3 Vp_k - 2 Vp_{k-1}
#   k0: 0;  k1: -1807.5;  k2: -2130 + 1205 = -925;  k3: -1563.75 + 1420 = -143.75;
#   k4: -851.25 + 1042.5 = 191.25
VC_D0 = [0.0, -1807.5, -925.0, -143.75, 191.25]

# jerk_delay = 1: j_k = jerk_{k-1} = [0 (jerk_{-1}), 0, 1000, 0, -500]
#   k0: Hhat = 0;                       Vp = 0
#   k1: Hhat = 0 - 0 = 0;               Vp = -102.5
#   k2: Hhat = -102.5 - 500 = -602.5;   Vp = -710
#   k3: Hhat = -710 - 0 = -710;         Vp = -771.25
#   k4: Hhat = -771.25 + 250 = -521.25; Vp = -533.75
HHAT_D1 = [0.0, 0.0, -602.5, -710.0, -521.25]
VP_D1 = [0.0, -102.5, -710.0, -771.25, -533.75]
# valve inversion: 3 Vp_k - 2 Vp_{k-1}
#   k1: -307.5;  k2: -2130 + 205 = -1925;  k3: -2313.75 + 1420 = -893.75;  k4: -1601.25 + 1542.5 = -58.75
VC_D1 = [0.0, -307.5, -1925.0, -893.75, -58.75]

# Saturation with inversion, v_limit = 900, jerk_delay = 0:
#   k1: Vp = -602.5, Vc = -1807.5 -> V = -900; anti-windup Vp = (-900 + 2*0)/3 = -300
#   k2: Hhat = -300 - 0 = -300; Vp = -407.5; Vc = -1222.5 + 600 = -622.5 (inside the limit)
#   k3: Hhat = -407.5 + 250 = -157.5; Vp = -218.75; Vc = -656.25 + 815 = 158.75
#   k4: Hhat = -218.75 + 250 = 31.25; Vp = 18.75; Vc = 56.25 + 437.5 = 493.75
HHAT_SAT_INV = [0.0, -500.0, -300.0, -157.5, 31.25]
VP_SAT_INV = [0.0, -300.0, -407.5, -218.75, 18.75]
VV_SAT_INV = [0.0, -900.0, -622.5, 158.75, 493.75]

# Saturation without inversion, v_limit = 600, jerk_delay = 0 (anti-windup: Vp = V_valve):
#   k1: Vp = -602.5 -> V = -600, Vp = -600
#   k2: Hhat = -600; Vp = -707.5 -> V = -600, Vp = -600
#   k3: Hhat = -600 + 250 = -350; Vp = -411.25
#   k4: Hhat = -411.25 + 250 = -161.25; Vp = -173.75
HHAT_SAT = [0.0, -500.0, -600.0, -350.0, -161.25]
VV_SAT = [0.0, -600.0, -600.0, -411.25, -173.75]

# enabled = false: V_valve = 0, Vp held at 0, so Hhat_k = -0.5 jerk_k = [0, -500, 0, 250, 250]
HHAT_OFF = [0.0, -500.0, 0.0, 250.0, 250.0]


def run_law(acc: list[float], step: float = L, **overrides: float) -> dict[str, list[float]]:
    law = TdcLaw(TdcParams(**{**BASE, **overrides}))
    rows: dict[str, list[float]] = {k: [] for k in ("a", "v", "jerk", "hhat", "u", "vp", "v_valve")}
    for x in acc:
        out = law.sample(x, step)
        assert out == law.v_valve
        for k in rows:
            rows[k].append(getattr(law, k))
    return rows


def close(actual: list[float], expected: list[float], rel: float = 1e-9, abs_: float = 1e-9) -> bool:
    return len(actual) == len(expected) and all(
        math.isclose(a, e, rel_tol=rel, abs_tol=abs_) for a, e in zip(actual, expected, strict=True)
    )


def test_estimators_hand_computed():
    r = run_law(ACC)
    assert close(r["a"], A_REF)
    assert close(r["v"], V_REF)
    assert close(r["jerk"], JERK_REF)
    assert close(r["u"], U_REF)


@pytest.mark.parametrize(
    "jerk_delay, inversion, hhat, vp, vvalve",
    [
        (0, True, HHAT_D0, VP_D0, VC_D0),
        (0, False, HHAT_D0, VP_D0, VP_D0),
        (1, True, HHAT_D1, VP_D1, VC_D1),
        (1, False, HHAT_D1, VP_D1, VP_D1),
    ],
)
def test_law_hand_computed(jerk_delay, inversion, hhat, vp, vvalve):
    r = run_law(ACC, jerk_delay=jerk_delay, valve_inversion=inversion)
    assert close(r["hhat"], hhat)
    assert close(r["vp"], vp)
    assert close(r["v_valve"], vvalve)


# zeta = 0.5 (everything else as above): K_D = 2 zeta w_n = 100, K_P = w_n^2 = 10000, so
# u_k = 0.5 (-100 a_k - 10000 v_k) = -50 a_k - 5000 v_k:
#   u = [0, -50 - 2.5, -50 - 7.5, -25 - 11.25, 0 - 12.5] = [0, -52.5, -57.5, -36.25, -12.5]
# jerk_delay = 0: Hhat_k = Vp_{k-1} - 0.5 jerk_k, Vp_k = Hhat_k + u_k
#   k1: Hhat = -500, Vp = -552.5;  k2: Hhat = -552.5, Vp = -610;  k3: Hhat = -610 + 250 = -360,
#   Vp = -396.25;  k4: Hhat = -396.25 + 250 = -146.25, Vp = -158.75
# valve inversion 3 Vp_k - 2 Vp_{k-1}: k1 -1657.5; k2 -1830 + 1105 = -725; k3 -1188.75 + 1220 = 31.25;
#   k4 -476.25 + 792.5 = 316.25
# (K_D = 2 zeta^2 w_n would give u_1 = -25 - 2.5 = -27.5.)
U_Z05 = [0.0, -52.5, -57.5, -36.25, -12.5]
HHAT_Z05 = [0.0, -500.0, -552.5, -360.0, -146.25]
VC_Z05 = [0.0, -1657.5, -725.0, 31.25, 316.25]


def test_law_hand_computed_at_zeta_one_half():
    r = run_law(ACC, zeta=0.5)
    assert close(r["u"], U_Z05)
    assert close(r["hhat"], HHAT_Z05)
    assert close(r["v_valve"], VC_Z05)


def test_saturation_anti_windup_with_inversion():
    r = run_law(ACC, v_limit=900.0)
    assert close(r["hhat"], HHAT_SAT_INV)
    assert close(r["vp"], VP_SAT_INV)
    assert close(r["v_valve"], VV_SAT_INV)


def test_saturation_anti_windup_without_inversion():
    r = run_law(ACC, v_limit=600.0, valve_inversion=False)
    assert close(r["hhat"], HHAT_SAT)
    assert close(r["vp"], VV_SAT)
    assert close(r["v_valve"], VV_SAT)


def test_disabled_is_passive_but_estimates():
    r = run_law(ACC, enabled=False)
    assert r["v_valve"] == [0.0] * 5
    assert r["vp"] == [0.0] * 5
    assert close(r["v"], V_REF)
    assert close(r["jerk"], JERK_REF)
    assert close(r["hhat"], HHAT_OFF)
    assert close(r["u"], U_REF)


def test_switching_on_starts_clean():
    # Off for k = 0..2, on from k = 3: Vp_2 = 0, so k3: Hhat = 0 + 250 = 250, Vp = 250 - 61.25 = 188.75
    # (no inversion); k4: Hhat = 188.75 + 250 = 438.75, Vp = 438.75 - 12.5 = 426.25
    law = TdcLaw(TdcParams(**{**BASE, "valve_inversion": False, "enabled": False}))
    out = [law.sample(x, L) for x in ACC[:3]]
    law.p.enabled = True
    out += [law.sample(x, L) for x in ACC[3:]]
    assert close(out, [0.0, 0.0, 0.0, 188.75, 426.25])


def test_first_sample_has_no_spike_and_leaky_tustin():
    # a = [1, 1, 1] with a_leak = 0: a_{-1} = a_0 -> jerk_0 = 0, v_0 = 0.0005 (1 + 1) = 0.001, v_1 = 0.002
    r = run_law([S, S, S])
    assert close(r["jerk"], [0.0, 0.0, 0.0])
    assert close(r["v"], [0.001, 0.002, 0.003])
    # Leak with a L / 2 = 0.1 (a = 200 rad/s): v_k = (0.9 v_{k-1} + 0.0005 (a_k + a_{k-1})) / 1.1,
    # a = [0, 1, 1]: v_0 = 0, v_1 = 0.0005/1.1 = 1/2200 = 4.545454545e-4,
    # v_2 = (0.9/2200 + 0.001)/1.1 = 3.1/2420 = 1.2809917355e-3
    r = run_law([0.0, S, S], a_leak=200.0 / (2.0 * math.pi))
    assert close(r["v"], [0.0, 4.5454545454545e-4, 1.2809917355372e-3], rel=1e-12)


def test_variable_step_uses_actual_L():
    # a = [0, 1] with L_1 = 0.002: jerk_1 = 1/0.002 = 500, v_1 = 0.001 (1 + 0) = 0.001
    law = TdcLaw(TdcParams(**BASE))
    law.sample(0.0, 0.001)
    law.sample(S, 0.002)
    assert math.isclose(law.jerk, 500.0) and math.isclose(law.v, 0.001)


def test_state_round_trip_of_law():
    law = TdcLaw(TdcParams(**BASE))
    for x in ACC[:2]:
        law.sample(x, L)
    snap = law.get_state()
    rest = [law.sample(x, L) for x in ACC[2:]]
    law.set_state(snap)
    assert [law.sample(x, L) for x in ACC[2:]] == rest


# ------------------------------------------------------------------------------------- FMU ----
@pytest.fixture(scope="module")
def fmu(tmp_path_factory) -> str:
    return str(build_fmu("TdcController", tmp_path_factory.mktemp("tdc_fmu")))


def fmu_start_values(**overrides) -> dict:
    return {**BASE, **overrides}


def simulate(fmu: str, acc: list[float], step: float, outputs: list[str], **params):
    times = np.arange(len(acc) + 1) * step
    values = list(acc) + [acc[-1]]
    signal = np.array(list(zip(times, values, strict=True)), dtype=[("time", float), ("acc_sensor", float)])
    return simulate_fmu(
        fmu,
        start_time=0.0,
        stop_time=times[-1],
        step_size=step,
        output_interval=step,
        input=signal,
        output=outputs,
        start_values=fmu_start_values(**params),
    )


@pytest.mark.parametrize("jerk_delay, inversion", [(0, True), (1, False)])
def test_fmu_reproduces_hand_sequence(fmu, jerk_delay, inversion):
    names = ["V_valve", "Hhat", "u", "Vc_prime", "v_est", "a_est", "jerk_est"]
    res = simulate(fmu, ACC, L, names, jerk_delay=jerk_delay, valve_inversion=inversion)
    # Row 0 is the initial output (0); row k+1 holds the outputs of the doStep at t_k = k L.
    assert all(res[n][0] == 0.0 for n in names)
    hhat, vp, vv = {
        (0, True): (HHAT_D0, VP_D0, VC_D0),
        (1, False): (HHAT_D1, VP_D1, VP_D1),
    }[(jerk_delay, inversion)]
    assert close(list(res["V_valve"][1:]), vv)
    assert close(list(res["Hhat"][1:]), hhat)
    assert close(list(res["Vc_prime"][1:]), vp)
    assert close(list(res["u"][1:]), U_REF)
    assert close(list(res["v_est"][1:]), V_REF)
    assert close(list(res["a_est"][1:]), A_REF)
    assert close(list(res["jerk_est"][1:]), JERK_REF)
    # ... and the pure module gives the same numbers bit for bit.
    pure = run_law(ACC, jerk_delay=jerk_delay, valve_inversion=inversion)
    assert list(res["V_valve"][1:]) == pure["v_valve"]


def test_fmu_saturation_and_disabled(fmu):
    res = simulate(fmu, ACC, L, ["V_valve", "Vc_prime"], v_limit=900.0)
    assert close(list(res["V_valve"][1:]), VV_SAT_INV)
    assert close(list(res["Vc_prime"][1:]), VP_SAT_INV)
    res = simulate(fmu, ACC, L, ["V_valve", "Hhat"], enabled=False)
    assert list(res["V_valve"]) == [0.0] * 6
    assert close(list(res["Hhat"][1:]), HHAT_OFF)


def test_fmu_units_and_validation(fmu):
    assert validate_fmu(fmu) == []
    md = read_model_description(fmu)
    units = {v.name: v.unit for v in md.modelVariables}
    expected = {
        "acc_sensor": "V",
        "V_valve": "V",
        "Hhat": "V",
        "u": "V",
        "Vc_prime": "V",
        "v_est": "m/s",
        "a_est": "m/s2",
        "jerk_est": "m/s3",
        "Mbar_p": "V/(m/s3)",
        "zeta": "1",
        "f_n": "Hz",
        "a_leak": "Hz",
        "valve_tau": "s",
        "sensor_sensitivity": "V/(m/s2)",
        "v_limit": "V",
        "sample_period": "s",
    }
    assert {k: units.get(k) for k in expected} == expected
    causality = {v.name: v.causality for v in md.modelVariables}
    assert causality["acc_sensor"] == "input"
    assert all(causality[n] == "output" for n in ("V_valve", "Hhat", "u", "Vc_prime", "v_est"))
    assert all(causality[n] == "parameter" for n in ("enabled", "valve_inversion", "jerk_delay", "Mbar_p"))
    starts = {v.name: v.start for v in md.modelVariables}
    assert float(starts["Mbar_p"]) == 0.04 and float(starts["f_n"]) == 22.0
    assert starts["enabled"] in ("true", True) and starts["jerk_delay"] in ("0", 0)
    with zipfile.ZipFile(fmu) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    assert "Timing" in root.get("description", "")


TDC_OUTPUTS = ("V_valve", "Hhat", "u", "Vc_prime", "v_est", "a_est", "jerk_est")


class Slave:
    """Thin fmpy FMU2Slave driver."""

    def __init__(self, fmu: str, outputs=TDC_OUTPUTS, **params):
        md = read_model_description(fmu)
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.types = {v.name: v.type for v in md.modelVariables}
        unzip = Path(fmu).with_suffix(".d")
        if not unzip.exists():
            with zipfile.ZipFile(fmu) as z:
                z.extractall(unzip)
        self.s = FMU2Slave(
            guid=md.guid,
            unzipDirectory=str(unzip),
            modelIdentifier=md.coSimulation.modelIdentifier,
            instanceName="tdc",
        )
        self.s.instantiate()
        self.s.setupExperiment(startTime=0.0)
        self.s.enterInitializationMode()
        for name, value in params.items():
            t = self.types[name]
            if t == "Boolean":
                self.s.setBoolean([self.vr[name]], [bool(value)])
            elif t == "Integer":
                self.s.setInteger([self.vr[name]], [int(value)])
            else:
                self.s.setReal([self.vr[name]], [float(value)])
        self.s.exitInitializationMode()
        self.out = [self.vr[n] for n in outputs]

    def step(self, t: float, h: float, acc: float) -> list[float]:
        self.s.setReal([self.vr["acc_sensor"]], [acc])
        self.s.doStep(currentCommunicationPoint=t, communicationStepSize=h)
        return self.s.getReal(self.out)

    def close(self):
        self.s.terminate()
        self.s.freeInstance()


def test_fmu_state_round_trip(fmu):
    acc = [S * math.sin(0.7 * k) for k in range(30)]
    h = 1e-4
    sl = Slave(fmu, **{**BASE, "v_limit": 1e9}, sample_period=3e-4)
    try:
        for k in range(10):
            sl.step(k * h, h, acc[k])
        state = sl.s.getFMUstate()
        blob = sl.s.serializeFMUstate(state)
        first = [sl.step(k * h, h, acc[k]) for k in range(10, 30)]
        sl.s.setFMUstate(state)
        again = [sl.step(k * h, h, acc[k]) for k in range(10, 30)]
        sl.s.setFMUstate(sl.s.deSerializeFMUstate(blob))
        third = [sl.step(k * h, h, acc[k]) for k in range(10, 30)]
        sl.s.freeFMUstate(state)
    finally:
        sl.close()
    assert first == again == third
    assert len({row[0] for row in first}) > 3  # the sequence does move


def test_fmu_non_finite_input_fails(fmu):
    sl = Slave(fmu)
    try:
        sl.step(0.0, 1e-3, 0.1)
        with pytest.raises(FMICallException):
            sl.step(1e-3, 1e-3, float("nan"))
    finally:
        sl.s.freeInstance()


def test_fmu_sample_period_holds_outputs(fmu):
    # h = 1e-4, sample_period = 1e-3: samples at t = 0, 1e-3, 2e-3 ... of acc_sensor(t) = S * 1000 t
    # (a ramp, a(t) = 1000 t m/s2), with L = 1e-3 in the law, outputs held for 10 steps.
    h, sp = 1e-4, 1e-3
    n = 35
    acc = [S * 1000.0 * k * h for k in range(n)]
    res = simulate(fmu, acc, h, ["V_valve", "a_est", "jerk_est", "v_est"], sample_period=sp)
    a = list(res["a_est"][1:])
    # samples at k = 0, 10, 20, 30 take a = 0, 1, 2, 3 and hold them for 10 steps
    assert close(a, [0.0] * 10 + [1.0] * 10 + [2.0] * 10 + [3.0] * 5)
    # jerk with L = 1e-3: (1 - 0)/1e-3 = 1000 from the second sample on
    assert close(list(res["jerk_est"][1:]), [0.0] * 10 + [1000.0] * 25)
    vv = list(res["V_valve"][1:])
    for start in (0, 10, 20):
        assert len(set(vv[start : start + 10])) == 1
    assert len({vv[0], vv[10], vv[20], vv[30]}) == 4
    pure = run_law([acc[k] for k in (0, 10, 20, 30)], step=sp)
    assert [vv[k] for k in (0, 10, 20, 30)] == pure["v_valve"]


# ------------------------------------------------------------------------- closed loop ----
# Ideal plant of eq. (7) with the valve lag of eq. (22), Table 2 numbers:
#   v' = a,  a' = -B v + q/M + d,  tau q' = -q + K V_valve
M_PLANT = 1.0 / ((2.518e-3 / 87.0) * (1.4 * 286.9 * 288.1 / 2.978e-4))  # kg/s per m/s3
B_PLANT = (2.518e-3 / 87.0) * (1.4 * 2.518e-3 * (3.51e5 + 1.01325e5) / 2.978e-4)  # 1/s2; P0 = 3.51 bar gauge
K_VALVE = 1e-4  # kg/s per V
TAU = 0.005


def closed_loop(h: float, t_end: float, a0: float, **params) -> tuple[np.ndarray, np.ndarray]:
    """Sampled-data loop: the controller samples a(t_k), the plant advances [t_k, t_k+h] holding V_valve.

    The plant starts at v = 0, q = 0 with an initial acceleration a0 (so H = 0 at the start).
    Returns the sample times and the true payload velocities.
    """
    A = np.array([[0.0, 1.0, 0.0], [-B_PLANT, 0.0, 1.0 / M_PLANT], [0.0, 0.0, -1.0 / TAU]])
    b = np.array([0.0, 0.0, K_VALVE / TAU])
    aug = np.zeros((4, 4))
    aug[:3, :3] = A
    aug[:3, 3] = b
    E = expm(aug * h)
    Ad, bd = E[:3, :3], E[:3, 3]
    law = TdcLaw(TdcParams(**{"a_leak": 0.0, "valve_tau": TAU, "v_limit": 1e9, **params}))
    x = np.array([0.0, a0, 0.0])
    n = int(round(t_end / h))
    vs = np.empty(n)
    for k in range(n):
        vs[k] = x[0]
        volts = law.sample(law.p.sensor_sensitivity * x[1], h)
        x = Ad @ x + bd * volts
    return np.arange(n) * h, vs


def desired_error(h: float, a0: float, t: np.ndarray, v: np.ndarray, f_n: float = 22.0, zeta: float = 1.0) -> float:
    """Max deviation from the desired response w'' + 2 zeta w_n w' + w_n^2 w = 0, relative to its peak.

    The controller's velocity estimate starts at v_est_0 = h a0 (Tustin over [-h, 0] with
    a_{-1} = a_0), so the desired dynamics act on w = v + c, c = h a0: w(0) = c, w'(0) = a0;
    critically damped, w(t) = (c + (a0 + w_n c) t) exp(-w_n t). Any zeta: the 2x2 matrix exponential.
    """
    w = 2 * math.pi * f_n
    c = h * a0
    step = expm(np.array([[0.0, 1.0], [-w * w, -2.0 * zeta * w]]) * (t[1] - t[0]))
    state, desired = np.array([c, a0]), np.empty(len(t))
    for k in range(len(t)):
        desired[k] = state[0] - c
        state = step @ state
    return float(np.max(np.abs(v - desired)) / np.max(np.abs(desired)))


#: The closed loop's largest measured deviation from the desired response is 0.027 (zeta = 2).
DESIRED_TOL = 0.035


def test_desired_response_at_zeta_one_is_the_closed_form():
    h, a0, w = 1e-4, 0.01, 2 * math.pi * 22.0
    t = np.arange(1000) * h
    closed = (h * a0 + (a0 + w * h * a0) * t) * np.exp(-w * t) - h * a0
    assert desired_error(h, a0, t, closed) < 1e-9


def test_mbar_prime_of_table2_is_the_plant_models():
    # M = ((A_p/m_p)(nRT/V_t))^-1 = 8.892e-5 kg/s per m/s3; M' = M/K = 0.889 V/(m/s3) (paper, section 4).
    # The loop below uses the Table 2 numbers; the plant FMU's model must have the same M, B and K.
    sys.path.insert(0, str(REPO / "fmus" / "pvi_plant"))
    import pvi_plant_model as pm

    plant = pm.PlantModel()
    assert math.isclose(1.0 / (plant.Ap / plant.m * plant.Cq), M_PLANT, rel_tol=1e-12)
    assert math.isclose(plant.Bp * plant.Ap / plant.m, B_PLANT, rel_tol=1e-12)
    assert (plant.K, plant.tau) == (K_VALVE, TAU)
    assert math.isclose(M_PLANT / K_VALVE, 0.889, rel_tol=2e-3)  # the paper's rounding


@pytest.mark.parametrize("jerk_delay, ratio", [(0, 1.0), (0, 0.5), (0, 1.5), (1, 0.5)])
def test_closed_loop_follows_desired_dynamics(jerk_delay, ratio):
    # Mbar = ratio * M; small L = 1e-4: jerk + K_D a + K_P v = 0 up to the time-delay estimate's one-sample
    # lag, measured 0.012-0.017 of the peak here and 0.006-0.027 at the other dampings below.
    h, a0 = 1e-4, 0.01
    t, v = closed_loop(h, 0.1, a0, Mbar_p=ratio * M_PLANT / K_VALVE, jerk_delay=jerk_delay)
    assert desired_error(h, a0, t, v) < DESIRED_TOL


@pytest.mark.parametrize("zeta, ratio", [(0.5, 1.0), (2.0, 1.0), (0.7, 0.5)])
def test_closed_loop_follows_desired_dynamics_at_other_damping(zeta, ratio):
    # The same check away from zeta = 1, where K_D = 2 zeta w_n and 2 zeta^2 w_n differ; and the
    # response is not the zeta = 1 one (so the check sees zeta at all).
    h, a0 = 1e-4, 0.01
    t, v = closed_loop(h, 0.1, a0, Mbar_p=ratio * M_PLANT / K_VALVE, zeta=zeta)
    assert desired_error(h, a0, t, v, zeta=zeta) < DESIRED_TOL
    assert desired_error(h, a0, t, v, zeta=1.0) > 0.1  # measured 0.27-0.52; with 2 zeta^2 w_n: 0.23-0.50


@pytest.mark.parametrize("params", [{"enabled": False}, {"f_n": 15.0}, {"valve_inversion": False}])
def test_closed_loop_check_discriminates(params):
    # The same comparison fails for the passive isolator, a detuned desired dynamics and (here
    # even unstable) no valve inversion, so the check above has teeth.
    h, a0 = 1e-4, 0.01
    t, v = closed_loop(h, 0.1, a0, **{"Mbar_p": M_PLANT / K_VALVE, **params})
    assert desired_error(h, a0, t, v) > 0.2


def test_literal_jerk_delay_is_marginal_at_mbar_equal_m():
    # jerk_delay = 1 with Mbar = M: Hhat_k = Vp_{k-1} - Vp_{k-2}, poles of z^2 - z + 1 on the unit
    # circle; the loop does not settle (it diverges here), while jerk_delay = 0 does (test above).
    h, a0 = 1e-4, 0.01
    t, v = closed_loop(h, 0.1, a0, Mbar_p=M_PLANT / K_VALVE, jerk_delay=1)
    assert desired_error(h, a0, t, v) > 1.0


def test_small_mbar_instability_at_1ms():
    # For small Mbar/M = m, eq. (32) with 1 - exp(-Ls) ~ Ls needs m > L (K_P - B) / K_D, which is
    # 0.069 at L = 1 ms, zeta = 1, f_n = 22 Hz: m = 0.1 settles, the paper's 0.04/0.889 = 0.045 grows.
    h, a0 = 1e-3, 0.01
    _, v_ok = closed_loop(h, 2.0, a0, Mbar_p=0.1 * M_PLANT / K_VALVE)
    _, v_bad = closed_loop(h, 2.0, a0, Mbar_p=0.04)
    assert np.max(np.abs(v_ok[-500:])) < 2 * h * a0  # settled at the offset -c
    assert np.max(np.abs(v_bad[-500:])) > 100 * np.max(np.abs(v_bad[:500]))


# ------------------------------------------------------------------------------- PID baseline ----
sys.path.insert(0, str(REPO / "fmus" / "pid_controller"))
from pid_law import PidLaw, PidParams  # noqa: E402

# Same input a = [0, 1, 1, 0.5, 0] (S = 2), L = 1e-3, a_leak = 0; kp = 1000, ki = 1e5, kd = 10.
# v = [0, 0.0005, 0.0015, 0.00225, 0.0025] (as above)
# x_k = x_{k-1} + 0.0005 (v_k + v_{k-1}), x_{-1} = 0, v_{-1} = v_0:
#   x0 = 0; x1 = 0.0005 * 0.0005 = 2.5e-7; x2 = 2.5e-7 + 0.0005 * 0.002 = 1.25e-6;
#   x3 = 1.25e-6 + 0.0005 * 0.00375 = 3.125e-6; x4 = 3.125e-6 + 0.0005 * 0.00475 = 5.5e-6
# V = -(10 a + 1000 v + 1e5 x):
#   k0: 0; k1: -(10 + 0.5 + 0.025) = -10.525; k2: -(10 + 1.5 + 0.125) = -11.625;
#   k3: -(5 + 2.25 + 0.3125) = -7.5625; k4: -(0 + 2.5 + 0.55) = -3.05
PID_BASE = dict(kp=1000.0, ki=1.0e5, kd=10.0, a_leak=0.0, sensor_sensitivity=S, v_limit=100.0)
X_PID = [0.0, 2.5e-7, 1.25e-6, 3.125e-6, 5.5e-6]
V_PID = [0.0, -10.525, -11.625, -7.5625, -3.05]


def run_pid(acc: list[float], step: float = L, **overrides) -> dict[str, list[float]]:
    law = PidLaw(PidParams(**{**PID_BASE, **overrides}))
    rows: dict[str, list[float]] = {k: [] for k in ("a", "v", "x", "v_valve")}
    for value in acc:
        law.sample(value, step)
        for k in rows:
            rows[k].append(getattr(law, k))
    return rows


def test_pid_hand_computed():
    r = run_pid(ACC)
    assert close(r["a"], A_REF)
    assert close(r["v"], V_REF)
    assert close(r["x"], X_PID, abs_=1e-15)
    assert close(r["v_valve"], V_PID)
    # saturation at 10 V: [0, -10, -10, -7.5625, -3.05]; disabled: all 0, estimators unchanged
    assert close(run_pid(ACC, v_limit=10.0)["v_valve"], [0.0, -10.0, -10.0, -7.5625, -3.05])
    off = run_pid(ACC, enabled=False)
    assert off["v_valve"] == [0.0] * 5 and close(off["x"], X_PID, abs_=1e-15)


def test_pid_first_sample_and_leak():
    # a = [1, 1]: v_0 = 0.0005 (1 + 1) = 0.001, x_0 = 0.0005 (0.001 + 0.001) = 1e-6; v_1 = 0.002,
    # x_1 = 1e-6 + 0.0005 (0.002 + 0.001) = 2.5e-6
    r = run_pid([S, S])
    assert close(r["v"], [0.001, 0.002]) and close(r["x"], [1e-6, 2.5e-6], abs_=1e-15)
    # leak c L / 2 = 0.1: v_0 = 0.001 / 1.1 = 9.0909090909e-4, x_0 = 0.001 v_0 / 1.1 = 8.2644628099e-7
    r = run_pid([S], a_leak=200.0 / (2.0 * math.pi))
    assert close(r["v"], [9.0909090909091e-4], rel=1e-12)
    assert close(r["x"], [8.2644628099174e-7], rel=1e-12, abs_=0.0)


@pytest.fixture(scope="module")
def pid_fmu(tmp_path_factory) -> str:
    return str(build_fmu("PidController", tmp_path_factory.mktemp("pid_fmu")))


def test_pid_fmu_reproduces_hand_sequence(pid_fmu):
    assert validate_fmu(pid_fmu) == []
    units = {v.name: v.unit for v in read_model_description(pid_fmu).modelVariables}
    assert units["V_valve"] == "V" and units["x_est"] == "m" and units["kd"] == "V/(m/s2)"
    times = np.arange(len(ACC) + 1) * L
    signal = np.array(list(zip(times, [*ACC, ACC[-1]], strict=True)), dtype=[("time", float), ("acc_sensor", float)])
    res = simulate_fmu(
        pid_fmu,
        stop_time=times[-1],
        step_size=L,
        output_interval=L,
        input=signal,
        output=["V_valve", "v_est", "x_est", "a_est"],
        start_values=PID_BASE,
    )
    assert close(list(res["V_valve"][1:]), V_PID)
    assert close(list(res["x_est"][1:]), X_PID, abs_=1e-15)
    assert close(list(res["v_est"][1:]), V_REF)
    assert list(res["V_valve"][1:]) == run_pid(ACC)["v_valve"]


def test_pid_fmu_state_round_trip(pid_fmu):
    sl = Slave(pid_fmu, outputs=("V_valve", "v_est", "x_est", "a_est"), **{**PID_BASE, "v_limit": 1e9})
    acc = [S * math.sin(0.7 * k) for k in range(20)]
    try:
        for k in range(5):
            sl.step(k * L, L, acc[k])
        state = sl.s.getFMUstate()
        first = [sl.step(k * L, L, acc[k]) for k in range(5, 20)]
        sl.s.setFMUstate(state)
        again = [sl.step(k * L, L, acc[k]) for k in range(5, 20)]
    finally:
        sl.close()
    assert first == again and len({row[0] for row in first}) > 3
