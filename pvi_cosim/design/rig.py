"""The realistic rig (issue #17): sensor chain, converter gains and height levelling, in one place.

The shipped scenarios (scenarios/*.yaml) carry these values as plant and levelling parameters;
the design commands (tune-pid, tune-tdc, calibrate-noise) build their plain-Python loops from here,
and tests/design/test_rig.py keeps the two equal. Datasheet figures and the calibration: docs/calibration.md
("Sensor chain").
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from pvi_cosim.design import levelling

G0 = 9.80665
SENSITIVITY = 10.0 / G0  # V/(m/s2), PCB 393B31: 10 V/g
#: PCB 393B31 broadband resolution 1 ug rms (1-10 000 Hz) read as a white floor:
#: 1e-6 g / sqrt(10 000 Hz) = 1e-8 g/sqrt(Hz), i.e. 1e-7 V/sqrt(Hz) at 10 V/g.
SENSOR_NOISE_PSD = 1.0e-14  # V2/Hz: (10 V/g * 1e-8 g/sqrt(Hz))^2
#: IEPE discharge time constant >= 10 s: first-order high-pass at 1/(2 pi 10 s).
SENSOR_HP_HZ = round(1.0 / (2.0 * math.pi * 10.0), 4)
#: The converter's own input noise [V rms at the ADC], calibrated to the paper's TDE error under
#: seismic input (pvi-cosim calibrate-noise; docs/calibration.md).
ADC_NOISE_RMS = 5.34e-4
NOISE_SEED = 1
#: Signal-conditioning gain in front of the ds1103 per experiment: x100 puts the payload's seismic
#: response (about 1e-4 m/s2 under TDC) at about 3 codes per 1e-4 m/s2; the hammer blow (2.2 m/s2)
#: needs x1 to stay inside +-10 V.
GAIN = {"seismic": 100.0, "hammer": 1.0, "combined": 1.0}
#: Levelling loop: crossover frequency [Hz], authority [V], displacement sensor noise [m rms].
LEVELLING_FC = 0.05
LEVELLING_LIMIT = 1.0
LEVELLING_NOISE = 1e-6


def plant_params(experiment: str) -> dict[str, Any]:
    """PviPlant parameters of the realistic rig for ``experiment`` (seismic, hammer, combined)."""
    return {"sensor_noise_psd": SENSOR_NOISE_PSD, "sensor_hp_hz": SENSOR_HP_HZ, "adc_noise_rms": ADC_NOISE_RMS,
            "conditioning_gain": GAIN[experiment], "noise_seed": NOISE_SEED}


def levelling_params(kind: str, controller: Mapping[str, Any], plant: Mapping[str, Any] | None = None,
                     f_c: float = LEVELLING_FC) -> dict[str, Any]:
    """LevellingController parameters for the active loop ``kind`` ("tdc" or "pid") with ``controller``."""
    inner = levelling.tdc_inner(controller) if kind == "tdc" else levelling.pid_inner(controller, plant)
    gains = levelling.design(inner, f_c)
    return {**{k: float(f"{v:.4g}") for k, v in gains.items()}, "v_limit": LEVELLING_LIMIT,
            "noise_rms": LEVELLING_NOISE, "noise_seed": NOISE_SEED}


def idealised_overrides(experiment: str) -> list[str]:
    """Scenario overrides (``--set`` form) that turn a shipped scenario back into the idealised rig:
    no sensor or converter noise, no high-pass, gain 1, an ideal converter in the seismic and combined
    experiments (the 16-bit one in the hammer), no levelling."""
    plant = "components.plant.parameters."
    sets = [f"{plant}sensor_noise_psd=0", f"{plant}sensor_hp_hz=0", f"{plant}adc_noise_rms=0",
            f"{plant}conditioning_gain=1", "components.levelling.parameters.enabled=false"]
    if experiment != "hammer":
        sets.append(f"{plant}adc_bits=0")
    return sets
