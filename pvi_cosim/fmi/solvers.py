"""The integrators of a model-exchange unit: CVode (the Sundials build that ships with fmpy) and
fixed-step explicit methods (forward Euler, classical Runge-Kutta 4).

An integrator sees the FMU only through an `OdeModel`: derivatives and event indicators at a time
and state, written into ctypes double buffers. It takes ONE step at a time (`advance`) and never
passes the stop time it is given, so the unit can call fmi2CompletedIntegratorStep after every
step, stop exactly at a time event and handle a state event where an indicator changed sign, as the
FMI standard asks (docs/model-exchange.md).
"""

from __future__ import annotations

import ctypes
import math
from typing import Protocol

import numpy as np

from pvi_cosim.core.errors import SimulationError

_PD = ctypes.POINTER(ctypes.c_double)
#: CVode's right-hand side and root callbacks with the N_Vectors as plain addresses (see CVode)
_RHS = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_double, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p)
_ROOT = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_double, ctypes.c_void_p, _PD, ctypes.c_void_p)


class OdeModel(Protocol):
    """An FMU in continuous-time mode, as the integrators see it."""

    nx: int
    nz: int

    def rhs(self, t: float, x: _PD, dx: _PD) -> None:
        """Derivatives at (t, x) into dx."""

    def indicators(self, t: float, x: _PD, z: _PD) -> None:
        """Event indicators at (t, x) into z."""


class Integrator(Protocol):
    #: the state after the last `advance` (or `reset`)
    x: np.ndarray
    t: float

    def reset(self, t: float, x: np.ndarray) -> None:
        """Restart at (t, x): after an event or new inputs, the right-hand side may have jumped."""

    def advance(self, t_stop: float) -> bool:
        """One step toward `t_stop`, never past it; True when an event indicator changed sign in it
        (then `t` is just past the crossing)."""

    def close(self) -> None:
        """Free what the integrator holds."""


def _ptr(a: np.ndarray) -> _PD:
    return a.ctypes.data_as(_PD)


def _crossed(z0: np.ndarray, z1: np.ndarray) -> bool:
    # FMI: an event where an indicator moves between the domains z > 0 and z <= 0
    return bool(np.any((z0 > 0) != (z1 > 0)))


class FixedStep:
    """Forward Euler or RK4 with steps of at most `h` (set before the first `advance`), equal within each
    stretch to a stop time.

    A state event is located by bisection of the step length (one fresh step from the step's start
    each time) until the crossing is bracketed to `_LOCATE` relative to the time; the step then ends
    just past it, like CVode's root finding.
    """

    _LOCATE = 1e-13

    def __init__(self, model: OdeModel, method: str, h: float | None, t0: float, x0: np.ndarray) -> None:
        if method not in ("euler", "rk4"):
            raise ValueError(method)
        self.model, self.method, self.h = model, method, h
        n, nz = model.nx, model.nz
        self.x = np.array(x0, dtype=float)
        self.t = t0
        self._k = [np.zeros(n) for _ in range(4)]
        self._tmp = np.zeros(n)
        self._z0 = np.zeros(nz)
        self._z1 = np.zeros(nz)
        self.reset(t0, self.x)

    def reset(self, t: float, x: np.ndarray) -> None:
        self.t = t
        self.x[:] = x
        if self.model.nz:
            self.model.indicators(t, _ptr(self.x), _ptr(self._z0))

    def _step(self, x0: np.ndarray, t: float, dt: float) -> np.ndarray:
        """One step of the method from (t, x0) over dt, as a new array."""
        f, (k1, k2, k3, k4), tmp = self.model.rhs, self._k, self._tmp
        f(t, _ptr(x0), _ptr(k1))
        if self.method == "euler":
            return x0 + dt * k1
        np.multiply(k1, 0.5 * dt, out=tmp)
        tmp += x0
        f(t + 0.5 * dt, _ptr(tmp), _ptr(k2))
        np.multiply(k2, 0.5 * dt, out=tmp)
        tmp += x0
        f(t + 0.5 * dt, _ptr(tmp), _ptr(k3))
        np.multiply(k3, dt, out=tmp)
        tmp += x0
        f(t + dt, _ptr(tmp), _ptr(k4))
        return x0 + dt / 6.0 * (k1 + 2.0 * (k2 + k3) + k4)

    def advance(self, t_stop: float) -> bool:
        t, rest = self.t, t_stop - self.t
        assert self.h is not None
        n = max(1, math.ceil(rest / self.h * (1.0 - 1e-12)))
        dt = rest / n
        x1 = self._step(self.x, t, dt)
        if self.model.nz:
            self.model.indicators(t + dt, _ptr(x1), _ptr(self._z1))
            if _crossed(self._z0, self._z1):
                dt, x1 = self._locate(t, dt)
                self.x[:] = x1
                self.t = t_stop if n == 1 and dt == rest else t + dt
                self.model.indicators(self.t, _ptr(self.x), _ptr(self._z0))
                return True
            self._z0[:] = self._z1
        self.x[:] = x1
        self.t = t_stop if n == 1 else t + dt
        return False

    def _locate(self, t: float, dt: float) -> tuple[float, np.ndarray]:
        lo, hi = 0.0, dt
        x_hi = self._step(self.x, t, dt)
        z = np.zeros(self.model.nz)
        while hi - lo > self._LOCATE * max(1.0, abs(t)):
            mid = 0.5 * (lo + hi)
            x_mid = self._step(self.x, t, mid)
            self.model.indicators(t + mid, _ptr(x_mid), _ptr(z))
            if _crossed(self._z0, z):
                hi, x_hi = mid, x_mid
            else:
                lo = mid
        return hi, x_hi

    def close(self) -> None:
        pass


class CVode:
    """Sundials CVode (BDF, dense Newton) through fmpy's ctypes bindings, with root finding on the
    event indicators. `atol` None: rtol times each state's nominal value (`nominals`).

    `one_step`: return after every internal step (an FMU that needs CompletedIntegratorStep); else
    run on to the stop time or a root in one call (CV_NORMAL with the stop time: no overshoot).
    The callbacks take the N_Vectors as addresses and look their data pointers up in a cache: CVode
    hands over the same few vectors every time, and fmpy's NV_DATA_S costs two casts a call."""

    def __init__(self, model: OdeModel, t0: float, x0: np.ndarray, rtol: float, atol: float | None,
                 nominals: np.ndarray, max_step: float | None, name: str, *, one_step: bool = True) -> None:
        from fmpy.sundials import (
            CV_BDF,
            NV_DATA_S,
            SUN_COMM_NULL,
            CVodeCreate,
            CVodeInit,
            CVodeReInit,
            CVodeRootInit,
            CVodeSetLinearSolver,
            CVodeSetMaxNumSteps,
            CVodeSetMaxStep,
            CVodeSetNoInactiveRootWarn,
            CVodeSVtolerances,
            CVRhsFn,
            CVRootFn,
            N_Vector,
            N_VNew_Serial,
            SUNContext,
            SUNContext_Create,
            SUNContext_PushErrHandler,
            SUNDenseMatrix,
            SUNErrHandlerFn,
            SUNLinSol_Dense,
        )
        from fmpy.sundials.libraries import sundials_cvode

        self.model, self.name = model, name
        self._data = NV_DATA_S
        self._nvector = N_Vector
        n = model.nx
        self._error: BaseException | None = None
        self._message = ""
        self.ctx = SUNContext()
        self._check(SUNContext_Create(SUN_COMM_NULL, ctypes.byref(self.ctx)), "SUNContext_Create")
        self._y = N_VNew_Serial(n, self.ctx)
        self.x = np.ctypeslib.as_array(NV_DATA_S(self._y), (n,))
        self.x[:] = x0
        self.t = t0
        self._abstol = N_VNew_Serial(n, self.ctx)
        tol = np.ctypeslib.as_array(NV_DATA_S(self._abstol), (n,))
        tol[:] = atol if atol is not None else rtol * np.where(np.abs(nominals) > 0, np.abs(nominals), 1.0)
        self._mem = ctypes.c_void_p(CVodeCreate(CV_BDF, self.ctx))
        # Kept as members: C holds only the pointers.
        self._f_raw = _RHS(self._rhs)
        self._g_raw = _ROOT(self._roots)
        self._f = ctypes.cast(self._f_raw, CVRhsFn)
        self._g = ctypes.cast(self._g_raw, CVRootFn)
        self._vectors: dict[int, _PD] = {}
        self._mode = 2 if one_step else 1  # CV_ONE_STEP, CV_NORMAL
        self._eh = SUNErrHandlerFn(self._on_error)
        self._check(SUNContext_PushErrHandler(self.ctx, self._eh, None), "SUNContext_PushErrHandler")
        mem = self._mem
        self._check(CVodeInit(mem, self._f, t0, self._y), "CVodeInit")
        self._check(CVodeSVtolerances(mem, rtol, self._abstol), "CVodeSVtolerances")
        self._check(CVodeRootInit(mem, model.nz, self._g), "CVodeRootInit")
        self._A = SUNDenseMatrix(n, n, self.ctx)
        self._ls = SUNLinSol_Dense(self._y, self._A, self.ctx)
        self._check(CVodeSetLinearSolver(mem, self._ls, self._A), "CVodeSetLinearSolver")
        self._check(CVodeSetMaxStep(mem, max_step if max_step else 0.0), "CVodeSetMaxStep")  # 0: no limit
        self._check(CVodeSetMaxNumSteps(mem, 100000), "CVodeSetMaxNumSteps")
        self._check(CVodeSetNoInactiveRootWarn(mem), "CVodeSetNoInactiveRootWarn")
        self._cvode = sundials_cvode.CVode
        self._reinit = CVodeReInit
        self._set_stop = sundials_cvode.CVodeSetStopTime  # not among fmpy's bindings: typed here
        self._set_stop.argtypes = [ctypes.c_void_p, ctypes.c_double]
        self._set_stop.restype = ctypes.c_int
        self._tret = ctypes.c_double()
        self._nz = model.nz

    def _vector(self, address: int) -> _PD:
        data = self._vectors.get(address)
        if data is None:
            data = self._vectors[address] = self._data(ctypes.cast(address, self._nvector))
        return data

    # C callbacks: an exception must not cross into C, so it is kept and CVode told to stop (-1).
    def _rhs(self, t: float, y: int, ydot: int, _user: object) -> int:
        try:
            vectors = self._vectors
            self.model.rhs(t, vectors.get(y) or self._vector(y), vectors.get(ydot) or self._vector(ydot))
            return 0
        except BaseException as exc:  # noqa: BLE001 - re-raised by advance()
            self._error = exc
            return -1

    def _roots(self, t: float, y: int, gout: _PD, _user: object) -> int:
        try:
            self.model.indicators(t, self._vectors.get(y) or self._vector(y), gout)
            return 0
        except BaseException as exc:  # noqa: BLE001 - re-raised by advance()
            self._error = exc
            return -1

    def _on_error(self, _line: int, func: bytes, _file: bytes, msg: bytes, code: int, *_: object) -> None:
        self._message = f"{(func or b'').decode()}: {(msg or b'').decode()} (code {code})"

    def _check(self, flag: int, what: str) -> None:
        if flag < 0:
            raise SimulationError(f"{self.name}: {what} failed (CVode flag {flag}) {self._message}".rstrip(),
                                  component=self.name, time=None)

    def reset(self, t: float, x: np.ndarray) -> None:
        self.x[:] = x
        self.t = t
        self._check(self._reinit(self._mem, t, self._y), "CVodeReInit")

    def advance(self, t_stop: float) -> bool:
        self._check(self._set_stop(self._mem, t_stop), "CVodeSetStopTime")
        flag = self._cvode(self._mem, ctypes.c_double(t_stop), self._y, ctypes.byref(self._tret), self._mode)
        if self._error is not None:
            error, self._error = self._error, None
            raise error
        if flag < 0:
            raise SimulationError(f"{self.name}: CVode failed at t = {self.t:.9g} s (flag {flag}): {self._message}",
                                  component=self.name, time=self.t)
        self.t = t_stop if flag == 1 else self._tret.value  # CV_TSTOP_RETURN lands on t_stop exactly
        return flag == 2  # CV_ROOT_RETURN

    def close(self) -> None:
        from fmpy.sundials.cvode import CVodeFree

        if self._mem:
            CVodeFree(ctypes.byref(self._mem))
            self._mem = ctypes.c_void_p()
