"""Sweep files: YAML -> validated `Sweep` -> the deterministic list of `Point`s to run.

A sweep names a base scenario and one of its cases, fixed overrides (`set`), grid axes (explicit
lists, linspace, logspace; combined as a full product) and seeded Monte Carlo draws (uniform,
loguniform, normal, integers, relative ±%). Every point is a list of `--set KEY=VALUE` overrides
applied to the base scenario with `scenario.apply_overrides`, so a point is exactly what
`pvi-cosim run BASE --case CASE --set ...` would run. Format: docs/sweeps.md.

Errors are `BadInput` with one line `<sweep file>: <key path>: <what is wrong>`.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from pvi_cosim.core.errors import BadInput
from pvi_cosim.core.system import System
from pvi_cosim.scenario.schema import (
    PathName,
    Scenario,
    ScenarioModel,
    format_validation,
    load_scenario_doc,
    load_yaml,
)

Finite = Annotated[float, Field(allow_inf_nan=False)]
Scalar = bool | int | float | str

#: Bump when what a point computes changes (metrics, the worker), so stored results are not reused.
POINT_RECIPE = "1"

MAX_POINTS = 100_000


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class RangeModel(_Strict):
    """`num` values from `start` to `stop`, both included; `[start, stop, num]` is accepted too."""

    start: Finite
    stop: Finite
    num: int = Field(ge=1, le=MAX_POINTS)

    @model_validator(mode="before")
    @classmethod
    def _from_list(cls, v: Any) -> Any:
        if isinstance(v, list | tuple):
            if len(v) != 3:
                raise ValueError("give [start, stop, num] or {start: .., stop: .., num: ..}")
            return {"start": v[0], "stop": v[1], "num": v[2]}
        return v


class AxisModel(_Strict):
    """One grid axis: exactly one of `values` (a plain list is read as values), `linspace`, `logspace`."""

    values: list[Scalar] | None = Field(default=None, min_length=1)
    linspace: RangeModel | None = None
    logspace: RangeModel | None = None

    @model_validator(mode="before")
    @classmethod
    def _plain_list(cls, v: Any) -> Any:
        return {"values": v} if isinstance(v, list | tuple) else v

    @model_validator(mode="after")
    def _one(self) -> AxisModel:
        given = [k for k in ("values", "linspace", "logspace") if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError("give exactly one of: a list of values, linspace, logspace")
        if self.logspace is not None and (self.logspace.start <= 0 or self.logspace.stop <= 0):
            raise ValueError("logspace start and stop must be > 0 (they are the end values, not exponents)")
        if self.values is not None:
            for v in self.values:
                if isinstance(v, float) and not math.isfinite(v):
                    raise ValueError("values must be finite")
        return self

    def points(self) -> list[Scalar]:
        if self.values is not None:
            return list(self.values)
        r = self.linspace or self.logspace
        assert r is not None
        fn = np.linspace if self.linspace is not None else np.geomspace
        return [float(x) for x in fn(r.start, r.stop, r.num)]


class NormalModel(_Strict):
    """Normal(mean, std), redrawn until inside [low, high] when those are given; `[mean, std]` too."""

    mean: Finite
    std: Finite = Field(gt=0)
    low: Finite | None = None
    high: Finite | None = None

    @model_validator(mode="before")
    @classmethod
    def _from_list(cls, v: Any) -> Any:
        if isinstance(v, list | tuple):
            if len(v) != 2:
                raise ValueError("give [mean, std] or {mean: .., std: .., low: .., high: ..}")
            return {"mean": v[0], "std": v[1]}
        return v

    @model_validator(mode="after")
    def _window(self) -> NormalModel:
        lo = -math.inf if self.low is None else self.low
        hi = math.inf if self.high is None else self.high
        if lo >= hi:
            raise ValueError(f"low ({lo:g}) must be below high ({hi:g})")
        # Rejection sampling must not loop for ever on a window far out in a tail.
        from scipy.stats import norm

        if norm.cdf((hi - self.mean) / self.std) - norm.cdf((lo - self.mean) / self.std) < 1e-3:
            raise ValueError("[low, high] holds less than 0.1 % of the distribution")
        return self


class RelativeModel(_Strict):
    """nominal · (1 + e), e uniform in ±percent/100 (or normal with std percent/100); a number = percent."""

    percent: Finite = Field(gt=0, lt=1000)
    nominal: Finite | None = Field(default=None, description="default: the base scenario's value")
    distribution: Literal["uniform", "normal"] = "uniform"

    @model_validator(mode="before")
    @classmethod
    def _from_number(cls, v: Any) -> Any:
        return {"percent": v} if isinstance(v, int | float) and not isinstance(v, bool) else v


class DrawModel(_Strict):
    """One Monte Carlo variable: exactly one distribution."""

    uniform: tuple[Finite, Finite] | None = None
    loguniform: tuple[Finite, Finite] | None = None
    normal: NormalModel | None = None
    integers: tuple[int, int] | None = Field(default=None, description="inclusive")
    relative: RelativeModel | None = None

    @model_validator(mode="after")
    def _one(self) -> DrawModel:
        kinds = ("uniform", "loguniform", "normal", "integers", "relative")
        given = [k for k in kinds if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError(f"give exactly one of: {', '.join(kinds)}")
        for k in ("uniform", "loguniform", "integers"):
            pair = getattr(self, k)
            if pair is not None and not pair[0] < pair[1]:
                raise ValueError(f"{k}: low {pair[0]} must be below high {pair[1]}")
        if self.loguniform is not None and self.loguniform[0] <= 0:
            raise ValueError("loguniform: bounds must be > 0")
        return self


class MonteCarloModel(_Strict):
    seed: int = Field(ge=0, description="numpy.random.default_rng seed: the same seed, the same points")
    draws: int = Field(ge=1, le=MAX_POINTS)
    vary: dict[str, DrawModel] = Field(min_length=1)


class StabilityModel(_Strict):
    """How a finished run is judged a limit cycle: the valve at its limit too often near the end."""

    signal: str = "controller.V_valve"
    limit: Finite = Field(default=10.0, gt=0)
    tail: Finite = Field(default=0.25, gt=0, le=1, description="fraction of the run at its end")
    max_saturation: Finite = Field(default=0.15, ge=0, le=1)


class MapModel(_Strict):
    x: str
    y: str
    metric: str = "settling_time_2pct_s"


class PlotsModel(_Strict):
    map: MapModel | None = None
    histograms: list[str] | None = Field(default=None, description="metrics; default: every numeric one")


class SweepModel(_Strict):
    name: PathName
    description: str | None = None
    scenario: str = Field(min_length=1, description="base scenario, relative to the sweep file")
    case: str = Field(min_length=1)
    set: dict[str, Any] = Field(default_factory=dict, description="overrides applied to every point")
    grid: dict[str, AxisModel] = Field(default_factory=dict)
    monte_carlo: MonteCarloModel | None = None
    stability: StabilityModel = Field(default_factory=StabilityModel)
    plots: PlotsModel = Field(default_factory=PlotsModel)

    @model_validator(mode="after")
    def _keys(self) -> SweepModel:
        seen: dict[str, str] = {}
        groups = [("set", self.set), ("grid", self.grid),
                  ("monte_carlo.vary", self.monte_carlo.vary if self.monte_carlo else {})]
        for group, keys in groups:
            for key in keys:
                if not key or any(not p for p in key.split(".")) or "=" in key:
                    raise ValueError(f"{group}: {key!r} is not a key path like controller.Mbar_p")
                if key in seen:
                    raise ValueError(f"{group}: {key} is also in {seen[key]}; a key may be set in one place")
                seen[key] = group
        n = 1
        for axis in self.grid.values():
            n *= len(axis.points())
        n *= self.monte_carlo.draws if self.monte_carlo else 1
        if n > MAX_POINTS:
            raise ValueError(f"{n} points is more than a sweep may have ({MAX_POINTS})")
        return self

    @field_validator("set")
    @classmethod
    def _set_values(cls, v: dict[str, Any]) -> dict[str, Any]:
        for key, value in v.items():
            try:
                json.dumps(value, allow_nan=False)
            except (TypeError, ValueError):
                raise ValueError(f"{key}: value must be a plain finite YAML value") from None
        return v


@dataclass(frozen=True)
class Point:
    """One run: `values` by sweep key (as written in the file), `overrides` as `--set` items."""

    index: int
    values: dict[str, Any]
    overrides: tuple[str, ...]
    key: str


def yaml_value(value: Any) -> str:
    """`value` as YAML text that `yaml.safe_load` reads back exactly.

    JSON is YAML, except that PyYAML (YAML 1.1) reads `1e-05` as a string: a float's mantissa
    needs a dot.
    """
    if isinstance(value, float):
        text = repr(value)
        if "e" in text and "." not in text.split("e")[0]:
            mantissa, _, exp = text.partition("e")
            text = f"{mantissa}.0e{exp}"
        return text
    return json.dumps(value, allow_nan=False)


def _format_sweep(where: str, exc: ValidationError) -> BadInput:
    return format_validation(where, exc, "docs/sweeps.md", model=SweepModel)


def _file_digest(path: Path) -> str:
    # The build cache stamps each built-in FMU with its source hash: stable across rebuilds.
    stamp = path.with_name(path.name + ".sha256")
    if stamp.is_file():
        return "src:" + stamp.read_text().strip()
    return "file:" + hashlib.sha256(path.read_bytes()).hexdigest()


class Sweep:
    """A validated sweep file, with its base scenario loaded (fixed `set` overrides applied)."""

    def __init__(self, model: SweepModel, path: Path, base: Scenario) -> None:
        self.model = model
        self.path = path
        self.where = str(path)
        self.base = base
        self.scenario_path = base.path
        self.scenario_digest = hashlib.sha256(base.path.read_bytes()).hexdigest()
        self._fmus: dict[str, str] | None = None
        self._doc: dict[str, Any] = {}

    @classmethod
    def load(cls, path: Path | str) -> Sweep:
        path = Path(path)
        doc = load_yaml(path)
        try:
            model = SweepModel.model_validate(doc)
        except ValidationError as exc:
            raise _format_sweep(str(path), exc) from None
        where = str(path)
        spath = Path(model.scenario)
        if not spath.is_absolute():
            spath = path.parent / spath
        if not spath.is_file():
            raise BadInput(f"{where}: scenario: base scenario {spath} not found")
        doc = load_scenario_doc(spath)
        base = Scenario.from_doc(doc, spath)
        if model.case not in base.cases:
            raise BadInput(f"{where}: case: {spath} has no case {model.case!r} (cases: {', '.join(base.cases)})")
        sweep = cls(model, path, base)
        sweep._doc = doc
        fixed = [f"{sweep.scenario_key(k, 'set')}={yaml_value(v)}" for k, v in model.set.items()]
        if fixed:
            try:
                base = Scenario.from_doc(doc, spath, fixed)
            except BadInput as exc:
                raise BadInput(f"{where}: set: {exc}") from None
            sweep.base = base
        for group, keys in (("grid", model.grid), ("monte_carlo.vary", model.monte_carlo.vary
                                                   if model.monte_carlo else {})):
            for key in keys:
                sweep.scenario_key(key, group)
        for key in ([model.plots.map.x, model.plots.map.y] if model.plots.map else []):
            if key not in model.grid:
                raise BadInput(f"{where}: plots.map: {key} is not a grid key ({', '.join(model.grid) or 'none'})")
        return sweep

    @property
    def name(self) -> str:
        return self.model.name

    @property
    def case(self) -> str:
        return self.model.case

    @property
    def keys(self) -> list[str]:
        """The varied keys, grid first, as written in the sweep file."""
        mc = self.model.monte_carlo
        return [*self.model.grid, *(mc.vary if mc else {})]

    def scenario_key(self, key: str, group: str) -> str:
        """The scenario key path a sweep key sets.

        `component.parameter` (two parts, the first a component of the base scenario) sets the
        parameter in the swept case's overlay, so it wins over a value the case itself sets; any
        other key is a scenario key path as `--set` takes it.
        """
        parts = key.split(".")
        comps = self.base.model.components
        if len(parts) == 2 and parts[0] in comps and parts[0] not in ScenarioModel.model_fields:
            return f"cases.{self.case}.components.{parts[0]}.parameters.{parts[1]}"
        if parts[0] not in ScenarioModel.model_fields:
            raise BadInput(f"{self.where}: {group}: {key}: neither component.parameter (components: "
                           f"{', '.join(comps)}) nor a scenario key ({', '.join(ScenarioModel.model_fields)})")
        return key

    def nominal(self, key: str) -> Any:
        """The base scenario's value of sweep key `key` in the swept case (FMU start value if unset)."""
        path = self.scenario_key(key, "monte_carlo.vary")
        parts = key.split(".")
        if path.startswith("cases."):
            from pvi_cosim.fmi.checks import fmu_info
            from pvi_cosim.fmi.fmu import coerce

            comp = self.base.system(self.case).component(parts[0])
            if parts[1] in comp.parameters:
                return comp.parameters[parts[1]]
            var = fmu_info(comp.fmu).variables.get(parts[1])
            if var is None or var.start is None:
                return None
            try:
                return coerce(var, {"true": True, "false": False}.get(str(var.start), var.start))
            except BadInput:
                return var.start
        node: Any = self.base.model.model_dump(by_alias=True)
        for p in parts:
            if isinstance(node, dict) and p in node:
                node = node[p]
            elif isinstance(node, list) and p.isdigit() and int(p) < len(node):
                node = node[int(p)]
            else:
                return None
        return node

    def points(self) -> list[Point]:
        """Every point: the full product of the grid axes, each with every Monte Carlo draw."""
        m = self.model
        fixed = [f"{self.scenario_key(k, 'set')}={yaml_value(v)}" for k, v in m.set.items()]
        axes = [(k, a.points()) for k, a in m.grid.items()]
        draws = self.draws()
        combos = itertools.product(*[vals for _, vals in axes]) if axes else [()]
        points = []
        for combo in combos:
            for draw in draws:
                values = {k: v for (k, _), v in zip(axes, combo, strict=True)}
                values.update(draw)
                overrides = fixed + [f"{self.scenario_key(k, 'grid')}={yaml_value(v)}" for k, v in values.items()]
                points.append(Point(len(points), values, tuple(overrides), self._key(overrides)))
        return points

    def draws(self) -> list[dict[str, Any]]:
        """The Monte Carlo draws (one empty draw without monte_carlo), from the file's seed alone."""
        mc = self.model.monte_carlo
        if mc is None:
            return [{}]
        rng = np.random.default_rng(mc.seed)
        columns: dict[str, list[Any]] = {}
        # Variables draw in file order, each its whole column: adding a variable at the end keeps
        # the earlier columns.
        for key, d in mc.vary.items():
            columns[key] = self._draw(key, d, rng, mc.draws)
        return [{k: col[i] for k, col in columns.items()} for i in range(mc.draws)]

    def _draw(self, key: str, d: DrawModel, rng: np.random.Generator, n: int) -> list[Any]:
        if d.uniform is not None:
            return [float(x) for x in rng.uniform(d.uniform[0], d.uniform[1], n)]
        if d.loguniform is not None:
            lo, hi = math.log(d.loguniform[0]), math.log(d.loguniform[1])
            return [float(math.exp(x)) for x in rng.uniform(lo, hi, n)]
        if d.integers is not None:
            return [int(x) for x in rng.integers(d.integers[0], d.integers[1], n, endpoint=True)]
        if d.normal is not None:
            nm = d.normal
            return [_truncated_normal(rng, nm.mean, nm.std, nm.low, nm.high) for _ in range(n)]
        rel = d.relative
        assert rel is not None
        nominal = rel.nominal if rel.nominal is not None else self.nominal(key)
        if isinstance(nominal, bool) or not isinstance(nominal, int | float) or not math.isfinite(float(nominal)):
            raise BadInput(f"{self.where}: monte_carlo.vary.{key}.relative: the base value is {nominal!r}, "
                           f"not a number; give relative.nominal")
        frac = rel.percent / 100.0
        if rel.distribution == "uniform":
            e = rng.uniform(-frac, frac, n)
        else:
            e = rng.normal(0.0, frac, n)
        return [float(nominal) * (1.0 + float(x)) for x in e]

    def _key(self, overrides: list[str]) -> str:
        if self._fmus is None:
            # The case's FMUs (built here on first use): a changed model is a new point.
            self._fmus = {c.name: _file_digest(c.fmu) for c in self.base.system(self.case).components}
        doc = {"recipe": POINT_RECIPE, "scenario": self.scenario_digest, "case": self.case,
               "fmus": self._fmus, "overrides": sorted(overrides)}
        return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:20]

    def check_points(self, points: list[Point]) -> dict[int, System]:
        """Validate every point as `pvi-cosim run` would (schema, files, FMU variables), before any
        run: each sweep key alone first, so an error names the key; returns the systems by index."""
        from pvi_cosim.scenario.prepare import prepare

        m = self.model
        fixed = [f"{self.scenario_key(k, 'set')}={yaml_value(v)}" for k, v in m.set.items()]
        first = points[0].values if points else {}
        for key, value in first.items():
            group = "grid" if key in m.grid else "monte_carlo.vary"
            try:
                item = f"{self.scenario_key(key, group)}={yaml_value(value)}"
                prepare(Scenario.from_doc(self._doc, self.scenario_path, [*fixed, item]), [self.case])
            except BadInput as exc:
                raise BadInput(f"{self.where}: {group}.{key}: {exc}") from None
        systems = {}
        for p in points:
            try:
                scenario = Scenario.from_doc(self._doc, self.scenario_path, list(p.overrides))
                systems[p.index] = prepare(scenario, [self.case])[self.case]
            except BadInput as exc:
                shown = ", ".join(f"{k}={v!r}" for k, v in p.values.items())
                raise BadInput(f"{self.where}: point {p.index} ({shown}): {exc}") from None
        return systems


def _truncated_normal(rng: np.random.Generator, mean: float, std: float, low: float | None,
                      high: float | None) -> float:
    lo = -math.inf if low is None else low
    hi = math.inf if high is None else high
    while True:
        x = float(rng.normal(mean, std))
        if lo <= x <= hi:
            return x
