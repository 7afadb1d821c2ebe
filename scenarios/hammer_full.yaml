# hammer.yaml's passive and tdc cases with the plant's full model: the polytropic chamber with
# varying volume and the diaphragm's Dahl hysteresis, advanced by RK4 (integrator 0 = auto picks it).
# scenarios/hammer_native_full.yaml is the same with the native C plant; tests keep them equal.
extends: hammer.yaml         # everything not written here is hammer.yaml's (docs/scenarios.md, "extends")
name: hammer_full
description: Hammer blow; polytropic chamber and Dahl hysteresis on; passive isolator vs. TDC.

components:
  plant:
    parameters:              # added to hammer.yaml's realistic rig
      nonlinear_chamber: true   # P (V/V_t)^n with V = V_t + A_p (x_p - x_b) (docs/plant.md)
      hyst_force: 5.0           # N: Dahl saturation force of the diaphragm
      hyst_stiffness: 1.0e5     # N/m: Dahl initial stiffness (the default, written out)

cases: !replace              # only hammer.yaml's passive and tdc
  passive:
    description: controller off, the pneumatic spring alone
    components:
      controller: {parameters: {enabled: false}}
      levelling: {parameters: {enabled: false}}   # valve closed: the gas mass holds the height
  tdc:
    description: TDC with the paper's gains (Mbar' = 0.04, zeta = 1, omega_n = 22 rad/s, L = 1 ms, a = 0.1 Hz)
    components:
      controller: {parameters: {enabled: true}}
      levelling: {parameters: {kp: 1.24, ki: 0.02997, kd: 9.109, f_filter: 0.15}}   # as hammer.yaml's tdc
