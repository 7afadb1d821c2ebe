"""Where the win64 FMU server's wine prefix lives."""

from __future__ import annotations

from pathlib import Path

from pvi_cosim.core import resources
from pvi_cosim.toolchain.server import wine_env


def test_wine_prefix_is_outside_the_checkout():
    # A wine prefix links dosdevices/z: to /; inside the checkout (build/fmus/wineprefix, as it was),
    # setuptools' walk of the tree followed it when a wheel was built, and the wheel test never ended.
    prefix = Path(wine_env()["WINEPREFIX"]).resolve()
    checkout = resources.CHECKOUT.resolve()
    assert checkout not in prefix.parents and prefix != checkout, prefix
    assert prefix == (resources.user_cache() / "wineprefix").resolve()
