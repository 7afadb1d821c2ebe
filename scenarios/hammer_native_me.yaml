# hammer_native_full.yaml with the native C plant run through its Model Exchange interface: the same C
# equations integrated by CVode over each 1 ms communication interval (docs/model-exchange.md), the
# sensor chain sampled at the plant's time events every T_sample = 1 ms. Everything else is
# hammer_native_full.yaml's; tests keep the two equal but for the plant's interface and solver.
extends: hammer_native_full.yaml
name: hammer_native_me
description: Hammer blow; native C plant (polytropic chamber, Dahl hysteresis) as a Model Exchange FMU under CVode; passive vs. TDC.

components:
  plant:
    interface: model-exchange  # the same FMU's ME interface, integrated by pvi-cosim
    solver: {method: cvode, rtol: 1.0e-6}   # CVode (BDF); atol = rtol x the states' nominal values
