# Stability and performance map of TDC over M̄' x f_n on the hammer scenario (docs/sweeps.md).
# 14 x 8 = 112 runs of 3 s; about 20 s on 2 cores (docs/sweeps.md): `pvi-cosim sweep scenarios/sweep_mbar_fn.yaml`.
name: mbar_fn
description: Hammer blow with TDC; 2 % settling time and loop stability over Mbar' and f_n.
scenario: hammer.yaml          # relative to this file
case: tdc
set:                           # applied to every point, like --set
  experiment.stop: 3.0
  disturbances.blow.times: [0.5]
grid:                          # full product of the axes
  controller.Mbar_p: {logspace: {start: 0.01, stop: 3.0, num: 14}}   # V/(m/s3); M' = 0.889
  controller.f_n: {linspace: {start: 5.0, stop: 40.0, num: 8}}       # Hz
plots:
  map: {x: controller.Mbar_p, y: controller.f_n, metric: settling_time_2pct_s}
