"""Shared fixtures: built FMUs (cached per session in a temp folder)."""

from __future__ import annotations

import signal
from pathlib import Path

import pytest

from pvi_cosim.toolchain.build import build_script

# A shell without job control (a CI runner's `cmd &`) starts background jobs with SIGINT ignored, and
# a process started so keeps it ignored: Python then installs no KeyboardInterrupt handler, and the
# Ctrl-C tests (ours and their subprocesses, which inherit the disposition) would test nothing. Give
# the suite the disposition a terminal gives it.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)
if signal.getsignal(signal.SIGTERM) is signal.SIG_IGN:
    signal.signal(signal.SIGTERM, signal.SIG_DFL)

TEST_FMUS = Path(__file__).parent / "fmus"


@pytest.fixture(scope="session")
def test_fmus(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The small test FMUs of tests/fmus, built once per session."""
    out = tmp_path_factory.mktemp("test_fmus")
    return {p.stem: build_script(p, out / f"{p.stem}.fmu") for p in sorted(TEST_FMUS.glob("*.py"))}


def _c_fmu_builder():  # noqa: ANN202 - a module loaded by path (tests/ is not a package)
    import importlib.util

    spec = importlib.util.spec_from_file_location("build_c", TEST_FMUS / "c" / "build_c.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="session")
def c_fmus(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The C test FMUs of tests/fmus/c (FMI 2.0 and 3.0), compiled once per session with gcc."""
    build_c = _c_fmu_builder()
    if build_c.compiler() is None:
        pytest.skip("the C test FMUs need a C compiler ($CC or gcc), none found")
    return build_c.build_all(tmp_path_factory.mktemp("c_fmus"))


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--skip-wheel", action="store_true",
                     help="skip the slow wheel-in-a-fresh-venv test (also PVI_COSIM_SKIP_WHEEL=1); CI runs it")


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "wheel: builds and installs the wheel in a fresh venv (slow)")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    import os

    if not (config.getoption("--skip-wheel") or os.environ.get("PVI_COSIM_SKIP_WHEEL") == "1"):
        return
    skip = pytest.mark.skip(reason="wheel test skipped on request (--skip-wheel / PVI_COSIM_SKIP_WHEEL=1)")
    for item in items:
        if "wheel" in item.keywords:
            item.add_marker(skip)
