"""Shared fixtures (built FMUs, cached per session) and the CI skip policy (docs/testing.md).

Skip policy: under CI (`$CI` set to anything but empty/0/false), a skipped test fails the session
unless it carries `@pytest.mark.optional("why this depends on the environment")`. Everything
else is "CI must run me": `.ci/run` installs what those tests need, so a skip there means a missing
install or a broken dependency, and the session says which tests skipped and why.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from pvi_cosim import kernel
from pvi_cosim.build import build_script

TEST_FMUS = Path(__file__).parent / "fmus"

pytest_plugins = ["pytester"]

_UNEXPECTED: list[tuple[str, str]] = []


def in_ci() -> bool:
    return os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no")


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "optional(reason): may skip on CI; the test needs something the "
                                       "environment may lack and .ci/run does not install (docs/testing.md)")


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo) -> pytest.TestReport:
    report = yield
    if report.skipped and not hasattr(report, "wasxfail") and item.get_closest_marker("optional") is None:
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
