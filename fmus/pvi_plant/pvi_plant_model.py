"""Physics of the one-DOF single-chamber pneumatic vibration isolator (PVI) plant.

Standard library only: this module is packed into the PviPlant FMU and must run in any host's
Python. The FMU (`PviPlant.py`) wraps `PlantModel`; a plain-Python loop can use it directly:

    model = PlantModel({"x_p0": 1e-4})
    for k in range(1000):
        model.step(k * 1e-3, 1e-3, (0.0, 0.0, 0.0, 0.0, 0.0))   # V_valve, x_base, v_base, a_base, F_d
        model.a_p, model.acc_sensor, ...

Everything is a deviation from static equilibrium, positive upward; gravity is balanced at the
operating point by the static pressure P0 (and the diaphragm preload). See docs/plant.md.
"""

from __future__ import annotations

import math
import random
from operator import mul

#: Parameter defaults: name -> value. The diaphragm k_d, c_d are calibrated to the paper's passive
#: figures (pvi_cosim/calibrate.py, docs/calibration.md).
DEFAULTS: dict[str, float | int | bool] = {
    "m_p": 87.0,
    "A_p": 2.518e-3,
    "V_t": 2.978e-4,
    # Absolute: the paper's 3.51 bar is a gauge reading (the chamber must carry the payload's weight;
    # docs/plant.md, "P0: gauge, not absolute"), plus one standard atmosphere.
    "P0": 3.51e5 + 1.01325e5,
    "R_gas": 286.9,
    "T_gas": 288.1,
    "n_poly": 1.4,
    "nonlinear_chamber": False,
    # Diaphragm stiffness and viscous damping, fitted to the passive figures (docs/calibration.md):
    # optimum 23073 N/m, 88.883 N.s/m, rounded to keep clear of the settling-time jump at 88.88.
    "k_d": 23080.0,
    "c_d": 89.0,
    "hyst_force": 0.0,
    "hyst_stiffness": 1e5,
    "valve_tau": 0.005,
    "valve_K": 1e-4,
    "valve_limit": 10.0,
    # Valve flow law: 0 = flow-control mode q = K V (the paper's eq. (22)); 1 = orifice valve, flow
    # through the spool opening from the supply (V > 0) or to the exhaust (V < 0), pressure dependent.
    "valve_model": 0,
    "supply_pressure": 7.0e5,
    "exhaust_pressure": 1.01325e5,
    "critical_ratio": 0.528,
    "sensor_sensitivity": 10.0 / 9.80665,
    "sensor_noise_rms": 0.0,
    # Sensor chain (docs/plant.md "Accelerometer and converter"): white noise density at the sensor
    # output over the chain's bandwidth, IEPE high-pass, conditioning gain, converter noise, ADC.
    "sensor_noise_psd": 0.0,
    "noise_bandwidth": 500.0,
    "sensor_hp_hz": 0.0,
    "conditioning_gain": 1.0,
    "adc_noise_rms": 0.0,
    "noise_seed": 0,
    "adc_bits": 16,
    "adc_range": 10.0,
    # Table-top structural mode between the payload's rigid body and the accelerometer (0 = off).
    "mode_hz": 0.0,
    "mode_zeta": 0.02,
    "max_substep": 1e-4,
    "integrator": 0,
    "x_p0": 0.0,
}

#: Input order of `PlantModel.step`.
INPUT_NAMES = ("V_valve", "x_base", "v_base", "a_base", "F_d")

#: Integrator codes of the `integrator` parameter.
AUTO, RK4, EXACT = 0, 1, 2

_CACHE_LIMIT = 64


class PlantError(RuntimeError):
    """The model cannot continue (non-finite state, collapsed chamber volume)."""


def validate(p: dict) -> None:
    """Raise ValueError with a readable message if parameters `p` are unusable."""
    problems = []
    positive = ("m_p", "A_p", "V_t", "P0", "R_gas", "T_gas", "n_poly", "valve_tau", "max_substep")
    positive += ("adc_range", "noise_bandwidth", "conditioning_gain", "supply_pressure", "exhaust_pressure")
    positive += ("critical_ratio", "mode_zeta")
    nonneg = ("k_d", "c_d", "hyst_force", "hyst_stiffness", "valve_limit", "sensor_noise_rms")
    nonneg += ("sensor_noise_psd", "sensor_hp_hz", "adc_noise_rms", "mode_hz")
    for name in positive + nonneg + ("valve_K", "sensor_sensitivity", "x_p0"):
        value = p[name]
        if not isinstance(value, (int, float)) or not math.isfinite(value):
            problems.append(f"{name}={value!r} is not a finite number")
        elif name in positive and value <= 0:
            problems.append(f"{name}={value!r} must be > 0")
        elif name in nonneg and value < 0:
            problems.append(f"{name}={value!r} must be >= 0")
    if not 0 <= int(p["adc_bits"]) <= 32:
        problems.append(f"adc_bits={p['adc_bits']!r} must be in 0..32 (0 = no quantization)")
    if int(p["valve_model"]) not in (0, 1):
        problems.append(f"valve_model={p['valve_model']!r} must be 0 (flow-control, q = K V) or 1 (orifice)")
    if not problems and not 0.0 < p["critical_ratio"] < 1.0:
        problems.append(f"critical_ratio={p['critical_ratio']!r} must be in (0, 1)")
    if not problems and int(p["valve_model"]) == 1 and not p["exhaust_pressure"] < p["P0"] < p["supply_pressure"]:
        problems.append("the orifice valve needs exhaust_pressure < P0 < supply_pressure")
    if int(p["integrator"]) not in (AUTO, RK4, EXACT):
        problems.append(f"integrator={p['integrator']!r} must be 0 (auto), 1 (RK4) or 2 (exact)")
    elif int(p["integrator"]) == EXACT and (p["nonlinear_chamber"] or p["hyst_force"] != 0 or int(p["valve_model"])):
        problems.append(
            "integrator=2 (exact discretization) needs a linear model: "
            "set nonlinear_chamber=false, hyst_force=0 and valve_model=0, or use integrator=0 (auto) / 1 (RK4)"
        )
    if not problems and p["nonlinear_chamber"] and p["V_t"] + p["A_p"] * p["x_p0"] <= 0:
        problems.append("x_p0 collapses the chamber volume (V_t + A_p*x_p0 <= 0)")
    if problems:
        raise ValueError("invalid PviPlant parameters: " + "; ".join(problems))


# --------------------------------------------------------------------------------------------
# Matrix exponential in pure Python (balancing + scaling and squaring + Taylor series)


def _matmul(a: list[list[float]], b: list[list[float]]) -> list[list[float]]:
    bt = list(zip(*b, strict=True))
    return [[sum(map(mul, row, col)) for col in bt] for row in a]


def expm(a: list[list[float]]) -> list[list[float]]:
    """exp(a) of a small square matrix (list of rows).

    The matrix is first balanced by a diagonal similarity with powers of two (Parlett-Reinsch),
    because the plant's entries span ~15 decades; then exp(B) = (exp(B/2^s))^(2^s) with a Taylor
    series for ||B/2^s||_1 <= 1/2 (truncation < 1e-20).
    """
    n = len(a)
    b = [list(map(float, row)) for row in a]
    d = [1.0] * n
    for _sweep in range(100):
        done = True
        for i in range(n):
            c = sum(abs(b[j][i]) for j in range(n) if j != i)
            r = sum(abs(b[i][j]) for j in range(n) if j != i)
            if c == 0.0 or r == 0.0:
                continue
            s = c + r
            f = 1.0
            g = r / 2.0
            while c < g:
                f *= 2.0
                c *= 4.0
            g = r * 2.0
            while c > g:
                f /= 2.0
                c /= 4.0
            if (c + r) / f < 0.95 * s:
                done = False
                d[i] *= f
                for j in range(n):
                    b[i][j] /= f
                    b[j][i] *= f
        if done:
            break
    norm = max(sum(abs(b[i][j]) for i in range(n)) for j in range(n))
    squarings = max(0, math.ceil(math.log2(norm / 0.5))) if norm > 0.5 else 0
    scale = 2.0**-squarings
    b = [[x * scale for x in row] for row in b]
    result = [[1.0 if i == j else 0.0 for j in range(n)] for i in range(n)]
    term = [row[:] for row in result]
    for k in range(1, 40):
        term = _matmul(term, b)
        term = [[x / k for x in row] for row in term]
        big = 0.0
        for i in range(n):
            ri, ti = result[i], term[i]
            for j in range(n):
                ri[j] += ti[j]
                big = max(big, abs(ti[j]))
        if big < 1e-20:
            break
    for _ in range(squarings):
        result = _matmul(result, result)
    return [[result[i][j] * d[i] / d[j] for j in range(n)] for i in range(n)]


# --------------------------------------------------------------------------------------------


class PlantModel:
    """One-DOF single-chamber PVI: payload, diaphragm (spring, damper, Dahl hysteresis),
    linear or polytropic chamber, first-order servo valve, accelerometer with ADC.

    States (deviation form): x_p, v_p, p = P - P0, q (valve mass flow), dm = m_gas - m_gas0, F_h.
    Outputs after `reset()`/`step()`: acc_sensor, a_p, v_p, x_p, P_chamber, mdot, F_diaphragm, m_gas.
    """

    def __init__(self, params: dict | None = None):
        self.params = dict(DEFAULTS)
        if params:
            unknown = sorted(set(params) - set(DEFAULTS))
            if unknown:
                raise ValueError(f"unknown PviPlant parameters: {', '.join(unknown)}")
            self.params.update(params)
        self.rng = random.Random(0)
        self.configure()
        self.reset()

    # ---- parameters ------------------------------------------------------------------------

    def configure(self, params: dict | None = None) -> None:
        """Validate and adopt parameters (keeps the current state); raises ValueError."""
        if params:
            merged = dict(self.params)
            merged.update(params)
        else:
            merged = self.params
        validate(merged)
        self.params = merged
        p = merged
        self.m = float(p["m_p"])
        self.Ap = float(p["A_p"])
        self.Vt = float(p["V_t"])
        self.P0 = float(p["P0"])
        self.RT = float(p["R_gas"]) * float(p["T_gas"])
        self.n = float(p["n_poly"])
        self.nonlinear = bool(p["nonlinear_chamber"])
        self.kd = float(p["k_d"])
        self.cd = float(p["c_d"])
        self.Fc = float(p["hyst_force"])
        self.sigma = float(p["hyst_stiffness"])
        self.tau = float(p["valve_tau"])
        self.K = float(p["valve_K"])
        self.vlim = float(p["valve_limit"])
        self.sens = float(p["sensor_sensitivity"])
        # Sensor noise per output sample: the white PSD over the chain's bandwidth plus the
        # plain rms, independent, so the variances add.
        self.noise = math.sqrt(float(p["sensor_noise_rms"]) ** 2
                               + float(p["sensor_noise_psd"]) * float(p["noise_bandwidth"]))
        self.adc_noise = float(p["adc_noise_rms"])
        self.gain = float(p["conditioning_gain"])
        self.hp_w = 2.0 * math.pi * float(p["sensor_hp_hz"])
        self.mode_w = 2.0 * math.pi * float(p["mode_hz"])
        self.mode_z = float(p["mode_zeta"])
        self.bits = int(p["adc_bits"])
        self.range = float(p["adc_range"])
        self.max_substep = float(p["max_substep"])
        self.orifice = int(p["valve_model"]) == 1
        if self.orifice:
            self.Ps = float(p["supply_pressure"])
            self.Pe = float(p["exhaust_pressure"])
            self.b_crit = float(p["critical_ratio"])
            # Normalised so that the mean of the filling and venting gains at P0 is valve_K:
            # the small-signal gain of the paper's flow-control model, split by the orifice law.
            self.g0 = 0.5 * (self.orifice_psi(self.Ps, self.P0) + self.orifice_psi(self.P0, self.Pe))
        self.hyst = self.Fc > 0.0
        # Linear chamber coefficients of eq. (2): dp/dt = -Bp (v_p - v_b) + Cq q.
        self.Bp = self.n * self.Ap * self.P0 / self.Vt
        self.Cq = self.n * self.RT / self.Vt
        self.m_gas0 = self.P0 * self.Vt / self.RT
        code = int(p["integrator"])
        if code == AUTO:
            code = RK4 if (self.nonlinear or self.hyst or self.orifice) else EXACT
        self.method = code
        if self.bits > 0:
            self.lsb = 2.0 * self.range / 2.0**self.bits
            self.code_max = 2 ** (self.bits - 1) - 1
            self.code_min = -(2 ** (self.bits - 1))
        else:
            self.lsb = 0.0
        self._phi: dict[float, tuple] = {}
        self._chain: dict[float, tuple] = {}

    def orifice_psi(self, p_up: float, p_down: float) -> float:
        """Pressure part of the orifice flow, P_up * phi(P_down / P_up) [Pa] (ISO 6358 form):
        choked (phi = 1) below the critical ratio b, elliptic above it, 0 without a pressure drop."""
        if p_up <= p_down:
            return 0.0
        r = p_down / p_up
        b = self.b_crit
        return p_up if r <= b else p_up * math.sqrt(1.0 - ((r - b) / (1.0 - b)) ** 2)

    def orifice_flow(self, Vc: float, P: float) -> float:
        """Steady orifice-valve mass flow [kg/s] at command Vc [V] and chamber pressure P [Pa]."""
        if Vc >= 0.0:
            return self.K * Vc * self.orifice_psi(self.Ps, P) / self.g0
        return -self.K * -Vc * self.orifice_psi(P, self.Pe) / self.g0

    @property
    def stiffness(self) -> float:
        """Linearized total stiffness k = n A_p^2 P0 / V_t + k_d [N/m]."""
        return self.Bp * self.Ap + self.kd

    @property
    def natural_frequency(self) -> float:
        """Undamped linear natural frequency sqrt(k / m_p) / 2 pi [Hz]."""
        return math.sqrt(self.stiffness / self.m) / (2.0 * math.pi)

    # ---- state -----------------------------------------------------------------------------

    def reset(self, inputs=(0.0, 0.0, 0.0, 0.0, 0.0)) -> None:
        """Initial state from the parameters; seeds the noise generator; computes the outputs.

        The payload starts at rest at x_p0 with the equilibrium gas mass m_gas0 = P0 V_t/(R T)
        in the chamber, as if displaced slowly from equilibrium with the valve closed: the linear
        chamber starts at p = -Bp (x_p0 - x_b), the polytropic one at P0 (V_t/V)^n.
        """
        V_valve, x_b, v_b, a_b, F_d = inputs
        self.rng.seed(int(self.params["noise_seed"]))
        x0 = float(self.params["x_p0"])
        self.x = x0
        self.v = 0.0
        if self.nonlinear:
            V = self.Vt + self.Ap * (x0 - x_b)
            if V <= 0:
                raise PlantError(f"initial chamber volume {V} m3 <= 0 (x_p0={x0}, x_base={x_b})")
            self.p = self.P0 * (self.Vt / V) ** self.n - self.P0
        else:
            self.p = -self.Bp * (x0 - x_b)
        self.q = 0.0
        self.dm = 0.0
        self.Fh = 0.0
        self.chain = None  # filter states of the sensor chain, set from the first output
        self._outputs(x_b, v_b, F_d, 0.0)

    def get_state(self) -> list:
        """Full internal state (JSON-friendly, fresh objects) for FMU state get/set."""
        version, internal, gauss_next = self.rng.getstate()
        return [
            [self.x, self.v, self.p, self.q, self.dm, self.Fh, self.acc_sensor, self.a_p, self.F_diaphragm,
             self.x_rel],
            [version, list(internal), gauss_next],
            None if self.chain is None else list(self.chain),
        ]

    def set_state(self, state) -> None:
        values, rng, chain = state
        self.chain = None if chain is None else [float(c) for c in chain]
        (self.x, self.v, self.p, self.q, self.dm, self.Fh, self.acc_sensor, self.a_p, self.F_diaphragm,
         self.x_rel) = (float(v) for v in values)
        self.rng.setstate((int(rng[0]), tuple(int(i) for i in rng[1]), rng[2]))
        self.P_chamber = self.P0 + self.p
        self.m_gas = self.m_gas0 + self.dm
        self.mdot = self.q
        self.v_p = self.v
        self.x_p = self.x

    # ---- stepping --------------------------------------------------------------------------

    def step(self, t: float, h: float, inputs) -> None:
        """Advance from t to t+h with inputs (V_valve, x_base, v_base, a_base, F_d) sampled at t.

        V_valve and F_d are held constant; the base follows x_b(t+s) = x_base + v_base s +
        a_base s^2/2. Raises PlantError on a non-finite state or collapsed chamber volume.
        """
        V_valve, x_b, v_b, a_b, F_d = inputs
        if h > 0.0:
            lim = self.vlim
            Vc = lim if V_valve > lim else (-lim if V_valve < -lim else V_valve)
            if self.method == EXACT:
                self._step_exact(h, Vc, F_d, x_b, v_b, a_b)
            else:
                self._step_rk4(h, Vc, F_d, x_b, v_b, a_b)
            if not math.isfinite(self.x + self.v + self.p + self.q + self.dm + self.Fh):
                raise PlantError(
                    f"non-finite plant state at t={t + h:.9g} s: x_p={self.x}, v_p={self.v}, "
                    f"P-P0={self.p}, q={self.q}, F_h={self.Fh} (inputs {tuple(inputs)})"
                )
        elif h < 0.0:
            raise PlantError(f"negative step size h={h}")
        self._outputs(x_b + (v_b + 0.5 * a_b * h) * h, v_b + a_b * h, F_d, h)

    def _chain_coefficients(self, h: float) -> tuple:
        """Discrete sensor-chain filters for step h: the table-top mode (Tustin prewarped at its
        frequency) and the IEPE high-pass (Tustin); cached per step size."""
        c = self._chain.get(h)
        if c is None:
            w, z = self.mode_w, self.mode_z
            if w > 0.0:
                K = w / math.tan(0.5 * w * h)
                a0 = K * K + 2.0 * z * w * K + w * w
                mode = ((2.0 * z * w * K + w * w) / a0, 2.0 * w * w / a0, (w * w - 2.0 * z * w * K) / a0,
                        (2.0 * w * w - 2.0 * K * K) / a0, (K * K - 2.0 * z * w * K + w * w) / a0)
            else:
                mode = None
            cc = 2.0 / h
            hp = (cc / (cc + self.hp_w), (cc - self.hp_w) / (cc + self.hp_w)) if self.hp_w > 0.0 else None
            c = self._chain[h] = (mode, hp)
        return c

    def _sensor(self, a: float, h: float) -> float:
        """The accelerometer chain: table-top mode, sensitivity, sensor noise, IEPE high-pass,
        conditioning gain, converter noise, clipping and quantization; returned referred back to
        the sensor's output (divided by the conditioning gain, as the rig's software would)."""
        if h > 0.0 and self.chain is not None:
            mode, hp = self._chain_coefficients(h)
            st = self.chain
            if mode is not None:
                b0, b1, b2, a1, a2 = mode
                y = b0 * a + st[0]
                st[0] = b1 * a - a1 * y + st[1]
                st[1] = b2 * a - a2 * y
                a = y
            u = self.sens * a
            if self.noise > 0.0:
                u += self.rng.gauss(0.0, self.noise)
            if hp is not None:
                g, r = hp
                y = g * (u - st[2]) + r * st[3]
                st[2], st[3] = u, y
                u = y
        else:
            # First output (reset): filters start in steady state with this input.
            u = self.sens * a
            if self.noise > 0.0:
                u += self.rng.gauss(0.0, self.noise)
            self.chain = [0.0, 0.0, u, u]
            if self.mode_w > 0.0:
                # Direct form II transposed at rest with input a (DC gain 1): y = a.
                mode, _hp = self._chain_coefficients(1e-3)
                b0, _b1, b2, _a1, a2 = mode
                self.chain[0], self.chain[1] = (1.0 - b0) * a, (b2 - a2) * a
        y = self.gain * u
        if self.adc_noise > 0.0:
            y += self.rng.gauss(0.0, self.adc_noise)
        r = self.range
        if self.lsb:
            c = round(y / self.lsb) if -r <= y <= r else (self.code_max if y > 0 else self.code_min)
            if c > self.code_max:
                c = self.code_max
            elif c < self.code_min:
                c = self.code_min
            y = c * self.lsb
        elif y > r:
            y = r
        elif y < -r:
            y = -r
        return y / self.gain

    def _outputs(self, x_b: float, v_b: float, F_d: float, h: float) -> None:
        F_dia = -self.kd * (self.x - x_b) - self.cd * (self.v - v_b) + self.Fh
        a = (self.Ap * self.p + F_d + F_dia) / self.m
        self.F_diaphragm = F_dia
        self.x_rel = self.x - x_b
        self.a_p = a
        self.v_p = self.v
        self.x_p = self.x
        self.P_chamber = self.P0 + self.p
        self.mdot = self.q
        self.m_gas = self.m_gas0 + self.dm
        self.acc_sensor = self._sensor(a, h)

    # Exact discretization of the linear model ----------------------------------------------

    def augmented_matrix(self) -> list[list[float]]:
        """Continuous-time matrix of [x, v, p, q, dm | Vc, F_d, x_b, v_b, a_b] (linear model)."""
        m, kd, cd = self.m, self.kd, self.cd
        z = [0.0] * 10
        rows = [list(z) for _ in range(10)]
        rows[0][1] = 1.0
        rows[1][0], rows[1][1], rows[1][2] = -kd / m, -cd / m, self.Ap / m
        rows[1][6], rows[1][7], rows[1][8] = 1.0 / m, kd / m, cd / m
        rows[2][1], rows[2][3], rows[2][8] = -self.Bp, self.Cq, self.Bp
        rows[3][3], rows[3][5] = -1.0 / self.tau, self.K / self.tau
        rows[4][3] = 1.0
        rows[7][8] = 1.0  # dx_b/ds = v_b
        rows[8][9] = 1.0  # dv_b/ds = a_b
        return rows

    def transition(self, h: float) -> tuple:
        """Rows of exp(M h) for the five dynamic states (cached per step size)."""
        phi = self._phi.get(h)
        if phi is None:
            mh = [[x * h for x in row] for row in self.augmented_matrix()]
            e = expm(mh)
            phi = tuple(tuple(e[i]) for i in range(5))
            if len(self._phi) >= _CACHE_LIMIT:
                self._phi.clear()
            self._phi[h] = phi
        return phi

    def _step_exact(self, h, Vc, F_d, x_b, v_b, a_b) -> None:
        # [x, v, p, q, dm]' = rows of exp(M h) . [x, v, p, q, dm, Vc, F_d, x_b, v_b, a_b], written out:
        # the same products summed in the same order as sum(map(mul, row, u)) (from the int 0, left to
        # right), so bit-identical, at a third of the cost (no iterator, specialized float ops).
        r0, r1, r2, r3, r4 = self.transition(h)
        x, v, p, q, dm = self.x, self.v, self.p, self.q, self.dm
        a0, a1, a2, a3, a4, a5, a6, a7, a8, a9 = r0
        b0, b1, b2, b3, b4, b5, b6, b7, b8, b9 = r1
        c0, c1, c2, c3, c4, c5, c6, c7, c8, c9 = r2
        d0, d1, d2, d3, d4, d5, d6, d7, d8, d9 = r3
        e0, e1, e2, e3, e4, e5, e6, e7, e8, e9 = r4
        self.x = 0 + a0 * x + a1 * v + a2 * p + a3 * q + a4 * dm + a5 * Vc + a6 * F_d + a7 * x_b + a8 * v_b + a9 * a_b
        self.v = 0 + b0 * x + b1 * v + b2 * p + b3 * q + b4 * dm + b5 * Vc + b6 * F_d + b7 * x_b + b8 * v_b + b9 * a_b
        self.p = 0 + c0 * x + c1 * v + c2 * p + c3 * q + c4 * dm + c5 * Vc + c6 * F_d + c7 * x_b + c8 * v_b + c9 * a_b
        self.q = 0 + d0 * x + d1 * v + d2 * p + d3 * q + d4 * dm + d5 * Vc + d6 * F_d + d7 * x_b + d8 * v_b + d9 * a_b
        self.dm = 0 + e0 * x + e1 * v + e2 * p + e3 * q + e4 * dm + e5 * Vc + e6 * F_d + e7 * x_b + e8 * v_b + e9 * a_b

    # Runge-Kutta 4 ---------------------------------------------------------------------------

    def _step_rk4(self, h, Vc, F_d, x_b0, v_b0, a_b) -> None:
        nsub = max(1, math.ceil(h / self.max_substep * (1.0 - 1e-12)))
        dt = h / nsub
        m, Ap, kd, cd, P0, n, RT, Vt = self.m, self.Ap, self.kd, self.cd, self.P0, self.n, self.RT, self.Vt
        Bp, Cq, Kq, itau = self.Bp, self.Cq, self.K * Vc, 1.0 / self.tau
        orifice = self.orifice
        hyst, Fc, sigma, nonlinear = self.hyst, self.Fc, self.sigma, self.nonlinear
        x, v, p, q, dm, Fh = self.x, self.v, self.p, self.q, self.dm, self.Fh

        def deriv(x, v, p, q, Fh, s):
            vb = v_b0 + a_b * s
            xb = x_b0 + (v_b0 + 0.5 * a_b * s) * s
            vr = v - vb
            a = (Ap * p + F_d - kd * (x - xb) - cd * vr + Fh) / m
            if nonlinear:
                V = Vt + Ap * (x - xb)
                if V <= 0.0:
                    raise PlantError(f"chamber volume collapsed: V={V} m3 (x_p - x_b = {x - xb} m)")
                dp = n / V * (RT * q - (P0 + p) * Ap * vr)
            else:
                dp = Cq * q - Bp * vr
            dFh = sigma * (-vr - abs(vr) * Fh / Fc) if hyst else 0.0
            qss = self.orifice_flow(Vc, P0 + p) if orifice else Kq
            return a, dp, (qss - q) * itau, dFh

        half = 0.5 * dt
        s = 0.0
        for k in range(nsub):
            s = k * dt
            a1, p1, q1, f1 = deriv(x, v, p, q, Fh, s)
            x2, v2, pp2, qq2, F2 = x + half * v, v + half * a1, p + half * p1, q + half * q1, Fh + half * f1
            a2, p2, q2, f2 = deriv(x2, v2, pp2, qq2, F2, s + half)
            x3, v3, pp3, qq3, F3 = x + half * v2, v + half * a2, p + half * p2, q + half * q2, Fh + half * f2
            a3, p3, q3, f3 = deriv(x3, v3, pp3, qq3, F3, s + half)
            x4, v4, pp4, qq4, F4 = x + dt * v3, v + dt * a3, p + dt * p3, q + dt * q3, Fh + dt * f3
            a4, p4, q4, f4 = deriv(x4, v4, pp4, qq4, F4, s + dt)
            w = dt / 6.0
            x += w * (v + 2.0 * (v2 + v3) + v4)
            v += w * (a1 + 2.0 * (a2 + a3) + a4)
            p += w * (p1 + 2.0 * (p2 + p3) + p4)
            dm += w * (q + 2.0 * (qq2 + qq3) + qq4)
            q += w * (q1 + 2.0 * (q2 + q3) + q4)
            Fh += w * (f1 + 2.0 * (f2 + f3) + f4)
        self.x, self.v, self.p, self.q, self.dm, self.Fh = x, v, p, q, dm, Fh
