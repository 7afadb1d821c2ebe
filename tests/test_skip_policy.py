"""The CI skip policy of tests/conftest.py: under $CI a skip fails the session unless marked optional."""

from __future__ import annotations

from pathlib import Path

import pytest

CONFTEST = Path(__file__).with_name("conftest.py")
TESTS = '''
import pytest

def test_runs():
    assert True

def test_needs_a_tool():
    pytest.skip("no frobnicator on PATH")

@pytest.mark.optional("a GPU the CI machine does not have")
def test_optional():
    pytest.skip("no GPU")
'''


@pytest.fixture
def suite(pytester: pytest.Pytester) -> pytest.Pytester:
    pytester.makeconftest(CONFTEST.read_text())
    pytester.makepyfile(test_policy=TESTS)
    return pytester


def test_an_unmarked_skip_fails_ci_and_is_named(suite: pytest.Pytester, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CI", "true")
    result = suite.runpytest("-p", "no:cacheprovider")
    result.assert_outcomes(passed=1, skipped=2)
    assert result.ret == pytest.ExitCode.TESTS_FAILED
    result.stdout.fnmatch_lines(["*test_needs_a_tool: *no frobnicator on PATH*"])
    assert "test_optional" not in result.stdout.str().split("skips CI must not have")[1]


def test_outside_ci_skips_pass_and_optional_skips_pass_in_ci(suite: pytest.Pytester,
                                                             monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("CI", raising=False)
    assert suite.runpytest("-p", "no:cacheprovider").ret == pytest.ExitCode.OK
    monkeypatch.setenv("CI", "true")
    assert suite.runpytest("-p", "no:cacheprovider", "-k", "runs or optional").ret == pytest.ExitCode.OK


def test_a_step_kernel_that_does_not_compile_fails_its_tests(pytester: pytest.Pytester,
                                                             monkeypatch: pytest.MonkeyPatch) -> None:
    # A compiler that rejects step_kernel.c (here: /bin/false) is an error of the kernel's tests, not a skip.
    pytester.makeconftest(CONFTEST.read_text())
    pytester.makepyfile(test_k='''
import pytest

@pytest.mark.usefixtures("kernel_built")
def test_uses_the_kernel():
    pass
''')
    monkeypatch.setenv("CC", "/bin/false")
    monkeypatch.setenv("PVI_COSIM_BUILD_DIR", str(pytester.path / "build"))
    result = pytester.runpytest("-p", "no:cacheprovider")
    result.assert_outcomes(errors=1)
    result.stdout.fnmatch_lines(["*step kernel unavailable: building step_kernel.c with /bin/false failed*"])
