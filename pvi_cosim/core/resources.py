"""Where the package finds what it ships and where it caches what it builds.

A source checkout keeps the FMU sources in `fmus/` and the scenarios in `scenarios/` beside the
package; a wheel carries the same trees as package data (`pvi_cosim/_fmus`, `pvi_cosim/_scenarios`,
mapped in pyproject.toml). The build cache is `build/` of a writable checkout, else the user's cache
directory (`$XDG_CACHE_HOME/pvi-cosim`, default `~/.cache/pvi-cosim`); `PVI_COSIM_BUILD_DIR` overrides
both.
"""

from __future__ import annotations

import os
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent.parent
#: The source checkout the package was imported from (or the site-packages folder of a wheel).
CHECKOUT = PACKAGE_DIR.parent


def _shipped(data_name: str, checkout_name: str) -> Path:
    data = PACKAGE_DIR / data_name
    return data if data.is_dir() else CHECKOUT / checkout_name


def fmu_sources() -> Path:
    """The folder of the built-in FMUs' sources (one subfolder per FMU, `common/`, `native/`)."""
    return _shipped("_fmus", "fmus")


def scenarios_dir() -> Path:
    """The shipped scenarios (`hammer.yaml`, ...) that commands such as `bench` and `sweep` read."""
    return _shipped("_scenarios", "scenarios")


def in_checkout() -> bool:
    """True when the package runs from a source checkout we may write into."""
    return (CHECKOUT / "pyproject.toml").is_file() and os.access(CHECKOUT, os.W_OK)


def user_cache() -> Path:
    """The user's cache folder for pvi-cosim (`$XDG_CACHE_HOME/pvi-cosim`), never inside the checkout:
    what holds links out of its own tree lives here (a wine prefix's `dosdevices/z:` points at `/`,
    which setuptools' walk of the checkout would follow when a wheel is built)."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "pvi-cosim"


def cache_root() -> Path:
    """The root of the build cache (FMUs under `fmus/`, the kernel under `fmus/kernel`, ...)."""
    env = os.environ.get("PVI_COSIM_BUILD_DIR")
    if env:
        return Path(env)
    if in_checkout():
        return CHECKOUT / "build" / "fmus"
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "pvi-cosim" / "fmus"
