# hammer_full.yaml (polytropic chamber, Dahl hysteresis, RK4) with the native C plant mapped in.
# hammer_native_plant.yaml with the full model switched on, under the native plant's parameter names;
# tests keep it equal to hammer_full.yaml.
extends: hammer_native_plant.yaml
name: hammer_native_full
description: Hammer blow; native C plant with polytropic chamber and Dahl hysteresis; passive vs. TDC.

components:
  plant:
    parameters:               # added to hammer_native_plant.yaml's realistic rig
      polytropic_chamber: true  # nonlinear_chamber of PviPlant
      F_hyst: 5.0               # N: hyst_force
      k_hyst: 1.0e5             # N/m: hyst_stiffness

cases:
  tdc:
    description: TDC with the paper's gains (Mbar' = 0.04, zeta = 1, omega_n = 22 rad/s, L = 1 ms, a = 0.1 Hz)
