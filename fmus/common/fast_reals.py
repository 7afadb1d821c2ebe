"""Batched get/set of Real variables for pythonfmu slaves (standard library only; packed into each FMU).

pythonfmu's `Fmi2Slave.get_real`/`set_real` look up every value reference, check its type with
isinstance and call a per-variable lambda, on every call: about 0.35 us per variable, which is more
than the plant's physics for a whole step once a master asks for a handful of variables. A master
asks for the same batch of value references every step, so the batch is resolved once into an
`operator.attrgetter` (get) or a list of (object, attribute) pairs (set) and reused. Variables
with side effects on get or set (parameters whose setter marks the model for reconfiguration) are
not in the fast tables and go through pythonfmu's path unchanged.
"""

from __future__ import annotations

from operator import attrgetter
from typing import Any

_MAX_PLANS = 64  # distinct batches kept; a master uses two or three


class FastReals:
    """Mixin for an Fmi2Slave: call `fast_get(vr, obj, attr)` / `fast_set(vr, obj, attr)` after registering."""

    def _fast_tables(self) -> tuple[dict, dict, dict, dict]:
        try:
            return self._fr_get, self._fr_set, self._fr_get_plans, self._fr_set_plans
        except AttributeError:
            self._fr_get, self._fr_set, self._fr_get_plans, self._fr_set_plans = {}, {}, {}, {}
            self._fr_alive = [True]
            return self._fr_get, self._fr_set, self._fr_get_plans, self._fr_set_plans

    def fast_get(self, vr: int, obj: Any, attr: str) -> None:
        """Reading Real `vr` is `getattr(obj, attr)` (no side effect)."""
        self._fast_tables()[0][vr] = (obj, attr)
        self._fr_get_plans.clear()
        self._fr_last_get = (None, None)
        self._retire_direct_plans()

    def fast_set(self, vr: int, obj: Any, attr: str) -> None:
        """Writing Real `vr` is `setattr(obj, attr, value)` (no side effect)."""
        self._fast_tables()[1][vr] = (obj, attr)
        self._fr_set_plans.clear()
        self._fr_last_set = (None, None)
        self._retire_direct_plans()

    def _retire_direct_plans(self) -> None:
        self._fr_alive[0] = False
        self._fr_alive = [True]

    def _pvi_direct_plan(self, kind: int, vrs: list[int]) -> tuple[tuple[tuple[dict, str], ...], list] | None:
        """For pvi-cosim's export layer (toolchain/lean/pvilean.c): the batch `vrs` of Real value
        references to get (kind 0) or set (kind 1) as (obj.__dict__, attribute) pairs, when every
        one is a plain instance attribute that no class attribute (a property) intercepts; the layer
        then moves the doubles itself, with no Python call, until `alive[0]` turns False (the tables
        changed). None: the layer calls get_real / set_real as usual."""
        table = self._fast_tables()[0 if kind == 0 else 1]
        pairs = []
        for vr in vrs:
            entry = table.get(vr)
            if entry is None:
                return None
            obj, attr = entry
            d = getattr(obj, "__dict__", None)
            if not isinstance(d, dict) or attr not in d or hasattr(type(obj), attr):
                return None
            pairs.append((d, attr))
        return (tuple(pairs), self._fr_alive) if pairs else None

    # The batch of the previous call is tried first (comparing two short lists is cheaper than
    # hashing a tuple of them), then the table of plans.
    _fr_last_get: tuple[list[int] | None, Any] = (None, None)
    _fr_last_set: tuple[list[int] | None, Any] = (None, None)

    def get_real(self, vrs: list[int]) -> list[float]:
        last, plan = self._fr_last_get
        if vrs != last:
            key = tuple(vrs)
            plan = self._fr_get_plans.get(key)
            if plan is None:
                plan = self._plan_get(key)
            self._fr_last_get = (list(vrs), plan)
        return plan()

    def set_real(self, vrs: list[int], values: list[float]) -> None:
        last, plan = self._fr_last_set
        if vrs != last:
            key = tuple(vrs)
            plan = self._fr_set_plans.get(key)
            if plan is None:
                plan = self._plan_set(key)
            self._fr_last_set = (list(vrs), plan)
        if plan.__class__ is tuple:
            obj, attr = plan
            setattr(obj, attr, values[0])
        elif plan.__class__ is _DictUpdate:
            plan.target.update(zip(plan.names, values, strict=True))
        elif plan:
            for (obj, attr), value in zip(plan, values, strict=True):
                setattr(obj, attr, value)
        else:
            super().set_real(list(vrs), values)  # type: ignore[misc]

    def _plan_get(self, key: tuple[int, ...]):  # noqa: ANN202
        table, _, plans, _ = self._fast_tables()
        pairs = [table.get(vr) for vr in key]
        if not key or None in pairs:
            vrs = list(key)

            def plan() -> list[float]:
                return super(FastReals, self).get_real(vrs)  # type: ignore[misc]
        else:
            objs = {id(o) for o, _ in pairs}
            if len(objs) == 1:
                obj, getter = pairs[0][0], attrgetter(*[a for _, a in pairs])
                if len(pairs) == 1:

                    def plan() -> list[float]:
                        return [getter(obj)]
                else:

                    def plan() -> list[float]:
                        return list(getter(obj))
            else:
                getters = [(o, attrgetter(a)) for o, a in pairs]

                def plan() -> list[float]:
                    return [g(o) for o, g in getters]
        if len(plans) >= _MAX_PLANS:
            plans.clear()
        plans[key] = plan
        return plan

    def _plan_set(self, key: tuple[int, ...]):  # noqa: ANN202
        _, table, _, plans = self._fast_tables()
        pairs = [table.get(vr) for vr in key]
        plan: Any = [] if (not key or None in pairs) else (pairs[0] if len(pairs) == 1 else pairs)
        if isinstance(plan, list) and plan and _plain_attributes(plan):
            plan = _DictUpdate(vars(plan[0][0]), tuple(a for _, a in plan))
        if len(plans) >= _MAX_PLANS:
            plans.clear()
        plans[key] = plan
        return plan


class _DictUpdate:
    """Set plain instance attributes of one object in one dict.update (one C call for the batch)."""

    __slots__ = ("target", "names")

    def __init__(self, target: dict, names: tuple[str, ...]) -> None:
        self.target, self.names = target, names


def _plain_attributes(pairs: list[tuple[Any, str]]) -> bool:
    """All on one object, each an entry of its __dict__ that no class attribute (property) intercepts."""
    obj = pairs[0][0]
    d = getattr(obj, "__dict__", None)
    if d is None or any(o is not obj for o, _ in pairs):
        return False
    cls = type(obj)
    return all(a in d and not hasattr(cls, a) for _, a in pairs)
