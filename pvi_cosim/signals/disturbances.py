"""Turn a scenario's `disturbances` section into the signals the master feeds to FMU inputs."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import TypeAdapter, ValidationError

from pvi_cosim.core.errors import BadInput
from pvi_cosim.signals import kinds, streams
from pvi_cosim.signals import sources as signals


def build_sources(spec: dict[str, dict[str, Any]], where: str, base_dir: Path) -> dict[str, object]:
    """Construct each named disturbance; BadInput naming `disturbances.<name>.<key>` on error."""
    sources: dict[str, object] = {}
    for name, params in spec.items():
        params = dict(params)
        kind = params.pop("kind")
        key = f"{where}: disturbances.{name}"
        spec_kind = kinds.get(kind) if isinstance(kind, str) else None
        if spec_kind is None:
            raise BadInput(f"{key}.kind: {kind!r} is not one of {', '.join(kinds.names())}")
        cls = spec_kind.source
        fields = {f.name for f in dataclasses.fields(cls)}
        for p in params:
            if p not in fields:
                raise BadInput(f"{key}.{p}: unknown key for a {kind} disturbance "
                               f"(keys: {', '.join(sorted(fields))})")
        for path_key in spec_kind.path_keys:
            if path_key not in params:
                continue
            p = Path(str(params[path_key]))
            params[path_key] = str(p if p.is_absolute() else base_dir / p)
            if not Path(params[path_key]).is_file():
                raise BadInput(f"{key}.{path_key}: {kind} file {params[path_key]} not found")
        types = {f.name: str(f.type) for f in dataclasses.fields(cls)}
        try:
            for p, v in params.items():
                if isinstance(v, float) and not math.isfinite(v):
                    raise BadInput(f"{key}.{p}: must be finite, got {v}")
                items = v if isinstance(v, list | tuple) else [v]
                if "bool" not in types[p] and any(isinstance(x, bool) for x in items):
                    raise BadInput(f"{key}.{p}: expected a {types[p]}, got a boolean")
            sources[name] = TypeAdapter(cls).validate_python(params)
            if spec_kind.check is not None:
                spec_kind.check(sources[name], f"{key}.{spec_kind.path_keys[0] if spec_kind.path_keys else 'kind'}")
        except ValidationError as exc:
            err = exc.errors()[0]
            loc = ".".join(str(x) for x in err["loc"])
            raise BadInput(f"{key}{'.' + loc if loc else ''}: {err['msg']}") from None
        except (TypeError, ValueError) as exc:
            raise BadInput(f"{key}: {exc}") from None
    return sources


def _drives(spec: dict[str, Any]) -> str | None:
    kind = kinds.get(spec["kind"])
    return kind.drives if kind else None


def has_force(spec: dict[str, dict[str, Any]]) -> bool:
    return any(_drives(p) == kinds.FORCE for p in spec.values())


def has_base_motion(spec: dict[str, dict[str, Any]]) -> bool:
    return any(_drives(p) == kinds.BASE_MOTION for p in spec.values())


def first_force_time(sources: dict[str, object]) -> float | None:
    """When the first force event (a hammer blow) starts, or None without force sources."""
    times = []
    for source in _split(sources)[0]:
        onset = kinds.of(source).onset
        t = onset(source) if onset else None
        if t is not None:
            times.append(t)
    return min(times) if times else None


def _split(sources: dict[str, object]) -> tuple[list[object], list[object]]:
    """(force sources, base-motion sources); table sources give their own signals (table_kind)."""
    forces = [s for s in sources.values() if kinds.of(s).drives == kinds.FORCE]
    return forces, [s for s in sources.values() if kinds.of(s).drives == kinds.BASE_MOTION]


def evaluate(sources: dict[str, object], t: np.ndarray, where: str) -> dict[str, np.ndarray]:
    """Signals on the grid `t`: force [N] and base displacement, velocity, acceleration."""
    forces, motions = _split(sources)
    try:
        force = signals.evaluate_force(forces, t) if forces else np.zeros_like(t)
        base = signals.evaluate_base_motion(motions, t) if motions else signals.BaseMotion.zeros(len(t))
    except (OSError, ValueError, KeyError) as exc:
        raise BadInput(f"{where}: disturbances: {exc}") from None
    out = {"force": force, "base_displacement": base.x, "base_velocity": base.v, "base_acceleration": base.a}
    for name, values in out.items():
        if not np.all(np.isfinite(values)):
            raise BadInput(f"{where}: disturbances: the {name} signal is not finite; check the magnitudes")
    return out


def evaluate_streams(sources: dict[str, object], start: float, step: float, n_steps: int,
                     where: str) -> dict[str, np.ndarray | streams.Stream]:
    """The same signals as `evaluate` on the grid start + k*step, k = 0..n_steps, with the same
    values, but without arrays over the whole grid where the source allows it:

    - the hammer force is a `streams.Sparse` stream (zero outside a few steps around each blow);
    - signals that are identically zero (no hammer; the base motion without ground-motion sources)
      are `streams.Constant(0.0)`;
    - ground motion (band-limited, jumping person, CSV record) stays an array over the whole grid:
      each is made by FFTs over the whole record (spectral synthesis or integration, the high-pass,
      zero-mean displacement over the record), so no sample is known before all are computed.
    """
    n = n_steps + 1
    forces, motions = _split(sources)
    grid: np.ndarray | None = None

    def full_grid() -> np.ndarray:
        nonlocal grid
        if grid is None:
            grid = start + np.arange(n) * step
        return grid

    out: dict[str, np.ndarray | streams.Stream] = {}
    try:
        force = streams.hammer_force(forces, start, step, n) if forces else streams.Constant(n, 0.0)
        if force is None:  # a grid the window evaluation cannot vouch for: the whole-grid way
            force = signals.evaluate_force(forces, full_grid())
        out["force"] = force
        if motions:
            base = signals.evaluate_base_motion(motions, full_grid())
            out.update(base_displacement=base.x, base_velocity=base.v, base_acceleration=base.a)
        else:
            rest = streams.Constant(n, 0.0)
            out.update(base_displacement=rest, base_velocity=rest, base_acceleration=rest)
    except (OSError, ValueError, KeyError) as exc:
        raise BadInput(f"{where}: disturbances: {exc}") from None
    for name, values in out.items():
        finite = all(np.all(np.isfinite(v)) for _, v in values.windows) if isinstance(values, streams.Sparse) \
            else isinstance(values, streams.Constant) or np.all(np.isfinite(values))
        if not finite:
            raise BadInput(f"{where}: disturbances: the {name} signal is not finite; check the magnitudes")
    return out
