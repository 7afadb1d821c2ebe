# The paper's seismic experiment (section 4.2.1): transmissibility from ground to payload acceleration.
name: seismic
description: Ground motion like a person jumping nearby (about VC-C); passive vs. TDC (paper Figs. 7-9, Table 3).

components:
  plant:
    fmu: PviPlant            # built-in; or a path to any FMI 2.0 co-simulation .fmu
    role: plant              # checked against docs/interfaces.md before the run
    parameters: {}
  controller:
    fmu: TdcController
    role: controller
    parameters:
      Mbar_p: 0.04           # V/(m/s3), eq. (25)
      zeta: 1.0              # eq. (24)
      f_n: 22.0              # Hz, eq. (24)
      a_leak: 0.1            # Hz, eq. (26)

connections:
  - {from: plant.acc_sensor, to: controller.acc_sensor}
  - {from: controller.V_valve, to: plant.V_valve}

disturbances:
  ground:
    kind: jumping            # impacts every 0.5 s exciting the floor; see docs/signals.md
    seed: 1

inputs:
  force: plant.F_d
  base_displacement: plant.x_base
  base_velocity: plant.v_base
  base_acceleration: plant.a_base

experiment:
  start: 0.0
  stop: 260.0              # 10 s transient + 50 non-overlapping 5 s segments (0.2 Hz bins)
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

cases:
  passive:
    description: controller off, the pneumatic spring alone
    components:
      controller: {parameters: {enabled: false}}
  tdc:
    description: TDC with the paper's gains
    components:
      controller: {parameters: {enabled: true}}
