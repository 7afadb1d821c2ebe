"""`make mutants`: plant each bug of mutants.yaml in a copy of the checkout and run the tests that must catch it.

Each mutant is one exact-text substitution (`file`, `old` -> `new`; `old` must occur exactly once,
so a stale mutant fails loudly instead of silently testing nothing) and the `tests` (pytest node ids)
that must fail with it. A mutant is *killed* when those tests fail (pytest exit code 1); it
*survives* when they pass, and any other outcome (an error collecting or running them) is an error.
Before the mutants, the union of all their tests runs once on the unmutated copy and must pass, so
a kill means the planted bug, not a test that was failing anyway.

The copy holds the tracked and untracked, non-ignored files (`git ls-files -co --exclude-standard`);
pytest runs there with the copy first on PYTHONPATH (ahead of the editable install) and one shared
build cache, keyed by source hashes, so a mutated FMU source or C file is rebuilt and the rest reused.

Usage: python tests/mutants/run_mutants.py [--only ID ...] [--fast] [--list] [--table]
Exit codes: 0 every mutant killed, 1 a mutant survived or errored, 2 bad mutants.yaml or baseline failure.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[2]
LIST = Path(__file__).with_name("mutants.yaml")


@dataclass(frozen=True)
class Mutant:
    id: str
    file: str
    old: str
    new: str
    tests: list[str]
    why: str
    fast: bool


def load(path: Path = LIST) -> list[Mutant]:
    """The mutants of `path`, checked: unique ids, every field present, `old` != `new`."""
    raw = yaml.safe_load(path.read_text())
    out: list[Mutant] = []
    for i, item in enumerate(raw):
        missing = {"id", "file", "old", "new", "tests", "why"} - set(item)
        if missing:
            raise ValueError(f"{path}: mutant {i}: missing {', '.join(sorted(missing))}")
        if item["old"] == item["new"]:
            raise ValueError(f"{path}: {item['id']}: old and new are the same text")
        out.append(Mutant(item["id"], item["file"], item["old"], item["new"], list(item["tests"]), item["why"],
                          bool(item.get("fast", False))))
    ids = [m.id for m in out]
    if len(set(ids)) != len(ids):
        raise ValueError(f"{path}: duplicate mutant ids")
    return out


def copy_checkout(dest: Path) -> None:
    """The checkout's tracked and untracked, non-ignored files into `dest`."""
    files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard", "-z"], cwd=ROOT, check=True,
                           capture_output=True).stdout.decode().split("\0")
    for name in filter(None, files):
        src = ROOT / name
        if src.is_file():
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / name)


def _check_applies(tree: Path, m: Mutant) -> None:
    count = (tree / m.file).read_text().count(m.old) if (tree / m.file).is_file() else 0
    if count != 1:
        raise ValueError(f"{m.file}: mutant {m.id}: the old text occurs {count} times (must be once): "
                         "update tests/mutants/mutants.yaml")


def apply(tree: Path, m: Mutant) -> None:
    _check_applies(tree, m)
    path = tree / m.file
    path.write_text(path.read_text().replace(m.old, m.new))


def run_tests(tree: Path, tests: list[str], env: dict[str, str]) -> tuple[int, str, list[str]]:
    """pytest's exit code, its summary line and the node ids that failed."""
    cmd = [sys.executable, "-m", "pytest", "-q", "-rf", "-p", "no:cacheprovider", *tests]
    done = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True)
    lines = done.stdout.strip().splitlines() or [""]
    failed = [ln.split()[1] for ln in lines if ln.startswith("FAILED ")]
    return done.returncode, lines[-1].strip("= "), failed


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="+", metavar="ID", help="run only these mutants")
    parser.add_argument("--fast", action="store_true", help="only the mutants marked fast (the CI subset)")
    parser.add_argument("--list", action="store_true", help="list the mutants and exit")
    parser.add_argument("--table", action="store_true", help="end with a markdown table: mutant, bug, caught by")
    args = parser.parse_args(argv)
    try:
        mutants = load()
    except (OSError, ValueError, yaml.YAMLError) as exc:
        print(f"tests/mutants/mutants.yaml: {exc}", file=sys.stderr)
        return 2
    if args.only:
        unknown = set(args.only) - {m.id for m in mutants}
        if unknown:
            print(f"tests/mutants/mutants.yaml: no mutant {', '.join(sorted(unknown))}", file=sys.stderr)
            return 2
        mutants = [m for m in mutants if m.id in args.only]
    if args.fast:
        mutants = [m for m in mutants if m.fast]
    if args.list:
        for m in mutants:
            print(f"{m.id:28s} {m.file}: {m.why}")
        return 0

    cache = Path(tempfile.mkdtemp(prefix="pvi-mutants-build-"))
    env = {**os.environ, "PVI_COSIM_BUILD_DIR": str(cache), "PYTHONDONTWRITEBYTECODE": "1"}
    env.pop("CI", None)  # the skip policy is the suite's business, not the mutants'
    results: list[tuple[str, str, float, str]] = []
    caught: dict[str, list[str]] = {}
    try:
        with tempfile.TemporaryDirectory(prefix="pvi-mutants-") as tmp:
            clean = Path(tmp) / "clean"
            copy_checkout(clean)
            for m in mutants:  # every mutant applies to the clean tree: a stale one fails before any run
                _check_applies(clean, m)
            union = sorted({t for m in mutants for t in m.tests})
            t0 = time.perf_counter()
            rc, tail, _ = run_tests(clean, union, {**env, "PYTHONPATH": str(clean)})
            print(f"baseline (unmutated, {len(union)} test ids): exit {rc}, {tail} "
                  f"[{time.perf_counter() - t0:.0f} s]", flush=True)
            if rc != 0:
                print("baseline: the mutants' tests fail without a mutant; fix them first", file=sys.stderr)
                return 2
            for m in mutants:
                tree = Path(tmp) / m.id
                shutil.copytree(clean, tree)
                apply(tree, m)
                t0 = time.perf_counter()
                rc, tail, failed = run_tests(tree, m.tests, {**env, "PYTHONPATH": str(tree)})
                verdict = "killed" if rc == 1 else "SURVIVED" if rc == 0 else f"ERROR (pytest exit {rc})"
                elapsed = time.perf_counter() - t0
                results.append((m.id, verdict, elapsed, tail))
                print(f"{m.id:28s} {verdict:10s} {elapsed:6.1f} s  {m.file}  [{tail}]", flush=True)
                caught[m.id] = failed
                for node in failed:
                    print(f"{'':28s} caught by {node}", flush=True)
                shutil.rmtree(tree, ignore_errors=True)
    except ValueError as exc:
        print(str(exc), file=sys.stderr)
        return 2
    finally:
        shutil.rmtree(cache, ignore_errors=True)
    if args.table:
        print("\n| mutant | file | bug | caught by |\n|---|---|---|---|")
        for m in mutants:
            tests = sorted({re.sub(r"\[.*\]$", "", t).removeprefix("tests/") for t in caught.get(m.id, [])})
            print(f"| `{m.id}` | `{m.file}` | {m.why} | {', '.join(f'`{t}`' for t in tests) or 'NOT CAUGHT'} |")
    killed = sum(v == "killed" for _, v, _, _ in results)
    print(f"{killed} of {len(results)} mutants killed in {sum(e for *_, e, _ in results):.0f} s")
    return 0 if killed == len(results) else 1


if __name__ == "__main__":
    sys.exit(main())
