# hammer.yaml's passive and tdc cases with the plant's full model: the polytropic chamber with
# varying volume and the diaphragm's Dahl hysteresis, advanced by RK4 (integrator 0 = auto picks it).
# scenarios/hammer_native_full.yaml is the same with the native C plant; tests keep them equal.
name: hammer_full
description: Hammer blow; polytropic chamber and Dahl hysteresis on; passive isolator vs. TDC.

components:
  plant:
    fmu: PviPlant            # built-in; or a path to any FMI 2.0 co-simulation .fmu
    role: plant              # checked against docs/interfaces.md before the run
    parameters:
      nonlinear_chamber: true   # P (V/V_t)^n with V = V_t + A_p (x_p - x_b) (docs/plant.md)
      hyst_force: 5.0           # N: Dahl saturation force of the diaphragm
      hyst_stiffness: 1.0e5     # N/m: Dahl initial stiffness (the default, written out)
  controller:
    fmu: TdcController
    role: controller
    parameters:
      Mbar_p: 0.04           # V/(m/s3), eq. (25)
      zeta: 1.0              # eq. (24)
      f_n: 3.50141           # Hz: omega_n = 22 rad/s, our reading of eq. (24) "omega_n = 22 Hz"
                             # (docs/findings.md); case tdc_literal runs 22 Hz as printed
      a_leak: 0.1            # Hz, eq. (26)

connections:
  - {from: plant.acc_sensor, to: controller.acc_sensor}
  - {from: controller.V_valve, to: plant.V_valve}

disturbances:
  blow:
    kind: hammer
    amplitude: -200.0        # N, downward
    width: 0.008             # s, half-sine
    times: [1.0]

inputs:
  force: plant.F_d
  base_displacement: plant.x_base
  base_velocity: plant.v_base
  base_acceleration: plant.a_base

experiment:
  start: 0.0
  stop: 8.0
  step: 0.001                # L = 1 ms, the controller's sampling period
  algorithm: sampled         # controller samples at t_k, plant advances holding its output
  order: [controller, plant]

record:
  interval: 0.001
  variables: [plant.a_p, plant.v_p, plant.x_p, plant.acc_sensor, plant.P_chamber, plant.mdot,
              controller.V_valve, controller.Vc_prime, controller.Hhat, controller.u]

limits:
  plant.P_chamber: [0.0, 2.0e6]   # Pa: a chamber below vacuum or far above supply means the loop diverged
  plant.x_p: [-0.02, 0.02]        # m: the isolator's stroke

saturation:                       # a valve held at its limit is a limit cycle, not control (docs/master.md)
  controller.V_valve: {limit: 10.0, max_fraction: 0.2, window: 1.0}

cases:
  passive:
    description: controller off, the pneumatic spring alone
    components:
      controller: {parameters: {enabled: false}}
  tdc:
    description: TDC with the paper's gains (Mbar' = 0.04, zeta = 1, omega_n = 22 rad/s, L = 1 ms, a = 0.1 Hz)
    components:
      controller: {parameters: {enabled: true}}
