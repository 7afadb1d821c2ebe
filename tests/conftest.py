"""Shared fixtures (built FMUs, cached per session) and the CI skip policy (docs/testing.md).

Skip policy: under CI (`$CI` set to anything but empty/0/false), a skipped test fails the session
unless it carries `@pytest.mark.optional("why this depends on the environment")`. Everything
else is "CI must run me": `.ci/run` installs what those tests need, so a skip there means a missing
install or a broken dependency, and the session says which tests skipped and why.
"""

from __future__ import annotations

import os
import signal
from pathlib import Path

import numpy as np
import pytest
from scipy import signal as sp_signal

from pvi_cosim.cosim import kernel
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

# The passive isolator, linear: Table 2 of the paper (pneumatic stiffness n A^2 P0 / V_t, P0 = 3.51 bar
# gauge = 4.52325 bar absolute, docs/plant.md) plus the
# diaphragm defaults k_d, c_d of fmus/pvi_plant; written out here, not read from the plant.
M_P, K_PASSIVE, C_PASSIVE = 87.0, 1.4 * 2.518e-3**2 * (3.51e5 + 1.01325e5) / 2.978e-4 + 23080.0, 89.0

pytest_plugins = ["pytester"]

_UNEXPECTED: list[tuple[str, str]] = []


def in_ci() -> bool:
    return os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no")


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "optional(reason): may skip on CI; the test needs something the "
                                       "environment may lack and .ci/run does not install (docs/testing.md)")
    config.addinivalue_line("markers", "wheel: builds and installs the wheel in a fresh venv (slow)")


def _skip_requested(item: pytest.Item) -> bool:
    """A skip the caller asked for (--skip-wheel) is not one CI must fail on."""
    return "wheel" in item.keywords and (item.config.getoption("--skip-wheel")
                                         or os.environ.get("PVI_COSIM_SKIP_WHEEL") == "1")


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo) -> pytest.TestReport:
    report = yield
    if report.skipped and not hasattr(report, "wasxfail") and item.get_closest_marker("optional") is None \
            and not _skip_requested(item):
        reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else str(report.longrepr)
        _UNEXPECTED.append((item.nodeid, reason))
    return report


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    if in_ci() and _UNEXPECTED and exitstatus == 0:
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter) -> None:
    if in_ci() and _UNEXPECTED:
        terminalreporter.section("skips CI must not have (mark optional only what .ci/run cannot install)")
        for nodeid, reason in _UNEXPECTED:
            terminalreporter.write_line(f"{nodeid}: {reason}")


@pytest.fixture(scope="session")
def kernel_built() -> None:
    """Fail (not skip) when a compiler is there but our step_kernel.c does not build or load."""
    if kernel.library() is None:
        pytest.fail(f"step kernel unavailable: {kernel.unavailable_reason()}", pytrace=False)


@pytest.fixture(scope="session")
def test_fmus(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The small test FMUs of tests/fmus, built once per session."""
    out = tmp_path_factory.mktemp("test_fmus")
    return {p.stem: build_script(p, out / f"{p.stem}.fmu") for p in sorted(TEST_FMUS.glob("*.py"))}


def passive_hammer_reference(t: np.ndarray, blow: float = 1.0, amplitude: float = -200.0,
                             width: float = 0.008) -> tuple[np.ndarray, np.ndarray]:
    """x_p, v_p of m x'' + c x' + k x = F for the hammer's half-sine held as its step average
    (the master feeds the mean force of each step), discretised exactly (zero-order hold)."""
    h = float(t[1] - t[0])
    a, b = np.clip(t - blow, 0.0, width), np.clip(t + h - blow, 0.0, width)
    force = amplitude * width / np.pi * (np.cos(np.pi * a / width) - np.cos(np.pi * b / width)) / h
    plant = (np.array([[0.0, 1.0], [-K_PASSIVE / M_P, -C_PASSIVE / M_P]]), np.array([[0.0], [1.0 / M_P]]),
             np.eye(2), np.zeros((2, 1)))
    _, y, _ = sp_signal.dlsim(sp_signal.cont2discrete(plant, h, method="zoh"), force)  # from rest at t[0]
    return y[:, 0], y[:, 1]


@pytest.fixture(scope="session")
def passive_isolator() -> tuple[float, float, float]:
    """(m_p [kg], k [N/m], c [N s/m]) of the linear passive isolator, from Table 2 and fmus/pvi_plant."""
    return M_P, K_PASSIVE, C_PASSIVE


@pytest.fixture(scope="session")
def passive_hammer():
    """Check a passive hammer run's payload x_p, v_p against `passive_hammer_reference`.

    The anchor of every chain (kernel, native, lean, libcosim, SSP, CLI): the passive plant is
    linear and its FMUs integrate it exactly, so the measured difference is rounding, 1.3e-14 of
    the peak over 1.5 s (hammer.yaml, Python plant); `rel` allows 100x that. The window must
    contain the blow, or the check would compare zeros.
    """

    def check(t: np.ndarray, x_p: np.ndarray, v_p: np.ndarray, *, blow: float = 1.0, rel: float = 1e-12) -> None:
        x_ref, v_ref = passive_hammer_reference(np.asarray(t, dtype=float), blow)
        assert np.max(np.abs(v_ref)) > 0.01, "the blow is not in the compared window"
        for name, got, want in (("x_p", x_p, x_ref), ("v_p", v_p, v_ref)):
            err = float(np.max(np.abs(np.asarray(got) - want)) / np.max(np.abs(want)))
            assert err <= rel, f"{name}: max error {err:.3g} of the peak against the exact passive response"

    return check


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


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if not (config.getoption("--skip-wheel") or os.environ.get("PVI_COSIM_SKIP_WHEEL") == "1"):
        return
    skip = pytest.mark.skip(reason="wheel test skipped on request (--skip-wheel / PVI_COSIM_SKIP_WHEEL=1)")
    for item in items:
        if "wheel" in item.keywords:
            item.add_marker(skip)
