# Robustness of TDC (at a stable M̄' = 0.1) to the plant differing from nominal (docs/sweeps.md),
# on the realistic rig of hammer.yaml (sensor noise, 16-bit converter, levelling).
# 50 seeded draws of 3 s; 10-12 s on 2 cores (docs/sweeps.md): `pvi-cosim sweep scenarios/sweep_robustness.yaml`.
name: robustness
description: Hammer blow with TDC; payload mass, valve lag and gain, and accelerometer noise drawn at random.
scenario: hammer.yaml          # relative to this file
case: tdc
set:
  experiment.stop: 3.0
  disturbances.blow.times: [0.5]
  controller.Mbar_p: 0.1       # inside the sampled loop's stable range (docs/stability.md)
  # levelling re-designed for M̄' = 0.1 (pvi-cosim design-levelling tdc Mbar_p=0.1 f_n=3.50141 zeta=1)
  levelling.kp: 3.1
  levelling.ki: 0.07492
  levelling.kd: 22.77
monte_carlo:
  seed: 20261214               # the same seed gives the same 50 points
  draws: 50
  vary:
    plant.m_p: {uniform: [60.0, 120.0]}        # kg; the controller keeps its nominal M̄'
    plant.valve_tau: {relative: 50}            # ±50 % around 5 ms; the controller still inverts 5 ms
    plant.valve_K: {relative: 50}              # ±50 % around 1e-4 kg/(s V)
    plant.sensor_noise_rms: {uniform: [0.0, 0.005]}   # V, on top of the realistic rig's noise (LSB 0.3 mV)
    plant.noise_seed: {integers: [0, 1000000]}
