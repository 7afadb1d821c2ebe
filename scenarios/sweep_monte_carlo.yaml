# Monte Carlo at scale (docs/sweeps.md "Monte Carlo at scale"): 10 000 seeded draws of 1.5-s hammer runs
# of scenarios/sweep_robustness.yaml's plant spread. `pvi-cosim sweep scenarios/sweep_monte_carlo.yaml --workers 2`;
# the parent streams each result to points/ and writes the table from there (its memory does not grow
# with the draws); the measured time and memory are in docs/sweeps.md.
name: monte_carlo
description: 10 000 hammer blows with TDC at M̄' = 0.1; payload mass, valve lag and gain, sensor noise drawn.
scenario: hammer.yaml          # relative to this file
case: tdc
set:
  experiment.stop: 1.5
  disturbances.blow.times: [0.5]
  controller.Mbar_p: 0.1       # inside the sampled loop's stable range (docs/stability.md)
  levelling.kp: 3.1            # the levelling of sweep_robustness.yaml, re-designed for M̄' = 0.1
  levelling.ki: 0.07492
  levelling.kd: 22.77
monte_carlo:
  seed: 20261218
  draws: 10000
  vary:
    plant.m_p: {uniform: [60.0, 120.0]}
    plant.valve_tau: {relative: 50}
    plant.valve_K: {relative: 50}
    plant.sensor_noise_rms: {uniform: [0.0, 0.005]}
    plant.noise_seed: {integers: [0, 1000000]}
plots:
  histograms: [settling_time_2pct_s, peak_response, tde_error_ratio, tail_saturation]
