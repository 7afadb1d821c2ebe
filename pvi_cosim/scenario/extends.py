"""`extends: other.yaml`: a scenario built on another one.

The parent (its own `extends` resolved first) is read, its relative file paths are rewritten so they
still point where the parent meant them to, and the child is merged onto it: mappings merge key by
key (the child wins), every other value — a list, a number, a string, null — replaces the parent's.
A mapping tagged `!replace` replaces the parent's mapping whole (how a child drops cases or the
parameters of an FMU it swaps out). A file that extends itself, directly or through others, is
refused with the chain.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pvi_cosim.core.errors import BadInput
from pvi_cosim.core.limits import MAX_DEPTH
from pvi_cosim.signals import kinds


class Replace(dict):
    """A mapping written `!replace {...}`: taken as it is, not merged onto the parent's."""


#: Names that are not file paths in `fmu:` (built-in and native FMUs): left as they are.
FmuNames = frozenset[str]


def resolve(path: Path, read: Callable[[Path], dict[str, Any]], fmu_names: FmuNames,
            _chain: tuple[Path, ...] = ()) -> dict[str, Any]:
    """The document of `path` with its `extends` chain merged in (`read` parses one file)."""
    doc = read(path)
    parent_ref = doc.pop("extends", None)
    if parent_ref is None:
        return plain(doc)
    chain = (*_chain, path.resolve())
    if not isinstance(parent_ref, str) or not parent_ref.strip():
        raise BadInput(f"{path}: extends: expected the path of another scenario file, got {parent_ref!r}")
    parent = Path(parent_ref)
    if not parent.is_absolute():
        parent = path.parent / parent
    if parent.resolve() in chain:
        cycle = " -> ".join(p.name for p in (*chain, parent.resolve()))
        raise BadInput(f"{path}: extends: {parent_ref} extends this file again ({cycle}); remove one link")
    if len(chain) > MAX_DEPTH:
        raise BadInput(f"{path}: extends: a chain of more than {MAX_DEPTH} files")
    if not parent.is_file():
        raise BadInput(f"{path}: extends: scenario file {parent} not found")
    try:
        base = resolve(parent, read, fmu_names, chain)
    except BadInput as exc:
        raise BadInput(f"{path}: extends: {exc}") from None
    rebase(base, parent.parent, path.parent, fmu_names)
    return merge(base, doc)


def merge(base: Any, child: Any) -> Any:
    """`child` merged onto `base`: mappings key by key (child wins), anything else replaced."""
    if isinstance(child, Replace) or not (isinstance(base, dict) and isinstance(child, dict)):
        return plain(child)
    out = dict(base)
    for key, value in child.items():
        out[key] = merge(base[key], value) if key in base else plain(value)
    return out


def plain(node: Any) -> Any:
    """`node` with every `Replace` turned into a plain dict (pydantic and YAML dumps see dicts only)."""
    if isinstance(node, dict):
        return {k: plain(v) for k, v in node.items()}
    if isinstance(node, list):
        return [plain(v) for v in node]
    return node


def _moved(value: str, old: Path, new: Path) -> str:
    """A relative path written in folder `old`, rewritten for a file in folder `new`."""
    if Path(value).is_absolute():
        return value
    target = os.path.normpath(old / value)
    return os.path.relpath(target, os.path.normpath(new))


def rebase(doc: dict[str, Any], old: Path, new: Path, fmu_names: FmuNames) -> None:
    """Rewrite `doc`'s relative file paths (FMUs, disturbance files) from folder `old` to folder `new`."""
    if os.path.normpath(old) == os.path.normpath(new):
        return

    def fmu_holders() -> list[dict[str, Any]]:
        holders = list((doc.get("components") or {}).values())
        for case in (doc.get("cases") or {}).values():
            if isinstance(case, dict):
                holders += list((case.get("components") or {}).values())
        return [h for h in holders if isinstance(h, dict)]

    for holder in fmu_holders():
        fmu = holder.get("fmu")
        if isinstance(fmu, str) and fmu not in fmu_names:
            holder["fmu"] = _moved(fmu, old, new)
    for spec in (doc.get("disturbances") or {}).values():
        kind = kinds.get(spec["kind"]) if isinstance(spec, dict) and isinstance(spec.get("kind"), str) else None
        for key in kind.path_keys if kind else ():
            if isinstance(spec.get(key), str):
                spec[key] = _moved(spec[key], old, new)
