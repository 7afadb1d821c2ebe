"""SI definitions of the units our FMUs declare, for modelDescription.xml and unit checks.

pythonfmu writes no units, so the build adds them (as UnitDefinitions); the master compares units
with `pvi_cosim.core.si_units`, which reads those definitions back.
"""

from __future__ import annotations

# Exponents of the FMI 2.0 BaseUnit attributes (kg, m, s, A, K, mol, cd, rad) and a factor.
_V = {"kg": 1, "m": 2, "s": -3, "A": -1}

UNITS: dict[str, dict[str, float]] = {
    "1": {},
    "s": {"s": 1},
    "Hz": {"s": -1},
    "1/s": {"s": -1},
    "1/s2": {"s": -2},
    "rad/s": {"rad": 1, "s": -1},
    "m": {"m": 1},
    "m2": {"m": 2},
    "m3": {"m": 3},
    "m/s": {"m": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2},
    "m/s3": {"m": 1, "s": -3},
    "kg": {"kg": 1},
    "kg/s": {"kg": 1, "s": -1},
    "kg/s2": {"kg": 1, "s": -2},
    "N/s": {"kg": 1, "m": 1, "s": -3},
    "Pa/s": {"kg": 1, "m": -1, "s": -3},
    "N": {"kg": 1, "m": 1, "s": -2},
    "N/m": {"kg": 1, "s": -2},
    "N.s/m": {"kg": 1, "s": -1},
    "Pa": {"kg": 1, "m": -1, "s": -2},
    "J": {"kg": 1, "m": 2, "s": -2},
    "K": {"K": 1},
    "J/(kg.K)": {"m": 2, "s": -2, "K": -1},
    "V": dict(_V),
    "kg/(s.V)": {"kg": 0, "m": -2, "s": 2, "A": 1},
    "V/(m/s2)": {"kg": 1, "m": 1, "s": -1, "A": -1},
    "V/(m/s3)": {"kg": 1, "m": 1, "s": 0, "A": -1},
    "V/(m/s)": {"kg": 1, "m": 1, "s": -2, "A": -1},
    "V/m": {"kg": 1, "m": 1, "s": -3, "A": -1},
    "V/(m.s)": {"kg": 1, "m": 1, "s": -4, "A": -1},
    "V.s": {"kg": 1, "m": 2, "s": -2, "A": -1},
    "V2/Hz": {"kg": 2, "m": 4, "s": -5, "A": -2},
    "V/s": {"kg": 1, "m": 2, "s": -4, "A": -1},
    "g": {"m": 1, "s": -2, "factor": 9.80665},
}

