"""tests/mutants/mutants.yaml stays runnable: every anchor occurs once and every catching test exists.

`make mutants` itself (about 4 min) is not part of the suite; this check is, so a rewrite that moves
a mutant's anchor or renames its test fails here instead of at the next mutation run.
"""

from __future__ import annotations

import importlib.util
import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("run_mutants", ROOT / "tests" / "mutants" / "run_mutants.py")
assert _spec is not None and _spec.loader is not None
run_mutants = importlib.util.module_from_spec(_spec)
sys.modules["run_mutants"] = run_mutants  # dataclasses look their module up there
_spec.loader.exec_module(run_mutants)
MUTANTS = run_mutants.load()


def test_there_are_at_least_15_mutants() -> None:
    assert len(MUTANTS) >= 15


@pytest.mark.parametrize("mutant", MUTANTS, ids=[m.id for m in MUTANTS])
def test_mutant_applies_and_names_existing_tests(mutant) -> None:  # noqa: ANN001
    assert (ROOT / mutant.file).read_text().count(mutant.old) == 1, f"{mutant.file}: stale anchor"
    assert mutant.tests
    for node in mutant.tests:
        path, _, name = node.partition("::")
        function = re.sub(r"\[.*\]$", "", name)
        assert re.search(rf"^def {function}\(", (ROOT / path).read_text(), re.M), node
