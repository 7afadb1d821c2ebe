"""The stdlib-only physics modules that the built-in FMUs wrap, imported directly (no FMI).

The plain loops (`pvi_cosim.design.loops`), the stability analysis and the calibration evaluate the
very code inside the FMUs, so a loop and a co-simulation cannot drift apart.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

from pvi_cosim.core.resources import fmu_sources

FMU_SOURCES = fmu_sources()


def _module(name: str, path: Path) -> ModuleType:
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def plant_module() -> ModuleType:
    """``pvi_plant_model`` (the plant physics of the PviPlant FMU)."""
    return _module("pvi_plant_model", FMU_SOURCES / "pvi_plant" / "pvi_plant_model.py")


def tdc_module() -> ModuleType:
    """``tdc_law`` (the law of the TdcController FMU)."""
    return _module("tdc_law", FMU_SOURCES / "tdc_controller" / "tdc_law.py")


def pid_module() -> ModuleType:
    """``pid_law`` (the law of the PidController FMU)."""
    return _module("pid_law", FMU_SOURCES / "pid_controller" / "pid_law.py")


def levelling_module() -> ModuleType:
    """``levelling_law`` (the law of the LevellingController FMU)."""
    return _module("levelling_law", FMU_SOURCES / "levelling_controller" / "levelling_law.py")
