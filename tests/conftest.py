"""Shared fixtures: built FMUs (cached per session in a temp folder)."""

from __future__ import annotations

from pathlib import Path

import pytest

from pvi_cosim.toolchain.build import build_script

TEST_FMUS = Path(__file__).parent / "fmus"


@pytest.fixture(scope="session")
def test_fmus(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The small test FMUs of tests/fmus, built once per session."""
    out = tmp_path_factory.mktemp("test_fmus")
    return {p.stem: build_script(p, out / f"{p.stem}.fmu") for p in sorted(TEST_FMUS.glob("*.py"))}
