"""The README is a quick start (docs/cli.md holds the reference): short, the two commands, links that
resolve; docs/cli.md names every command and option the parser has."""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import pytest

from pvi_cosim.app.cli import PASSTHROUGH, build_parser

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def test_readme_is_a_quick_start_with_the_two_commands():
    assert len(README.splitlines()) <= 45
    blocks = re.findall(r"```sh\n(.*?)```", README, re.S)
    assert len(blocks) == 1
    commands = [line.split("#")[0].strip() for line in blocks[0].splitlines() if line.strip()]
    assert commands == ["make hammer", "make test"]


@pytest.mark.parametrize("doc", ["README.md", "docs/cli.md", "docs/scenarios.md"])
def test_every_relative_link_resolves(doc):
    text = (ROOT / doc).read_text()
    targets = re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", text) + re.findall(r"(?<![\w/.])(docs/[\w-]+\.md)", text)
    base = (ROOT / doc).parent
    for target in targets:
        if "://" in target:
            continue
        path = (ROOT / target) if target.startswith("docs/") else (base / target)
        assert path.exists(), f"{doc}: {target}"
    assert targets


def _subcommands() -> dict[str, argparse.ArgumentParser]:
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


def test_docs_cli_names_every_command_and_option():
    cli = (ROOT / "docs" / "cli.md").read_text()
    for name, parser in _subcommands().items():
        assert re.search(rf"pvi-cosim (\S+ \| )*{re.escape(name)}\b", cli), name
        if name in PASSTHROUGH:
            continue  # their own --help; the reference names the command and its document
        for action in parser._actions:
            for flag in action.option_strings:
                if flag.startswith("--") and flag != "--help":
                    assert flag in cli, f"{name} {flag}"
