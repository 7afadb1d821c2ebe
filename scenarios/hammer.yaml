# The paper's direct-disturbance experiment (section 4.2.2): a rubber-hammer blow on the payload.
name: hammer
description: Hammer blow on the payload; passive isolator vs. TDC (paper Fig. 10, settling time).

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
  tdc_literal:
    description: the paper's gains with f_n = 22 Hz as printed (outside the sampled loop's stable range)
    expect: unstable         # a ~17 Hz limit cycle held by the valve limit (docs/stability.md)
    components:
      controller: {parameters: {enabled: true, f_n: 22.0}}
  pid:
    description: PID baseline, tuned for the hammer settling time with a 6 dB gain margin (docs/pid.md)
    components:
      controller:
        fmu: PidController
        parameters: {kp: 9365.0, ki: 238.0, kd: 333.5, a_leak: 0.1}
    record: [plant.a_p, plant.v_p, plant.x_p, plant.acc_sensor, plant.P_chamber, plant.mdot, controller.V_valve]
  tdc_tuned:
    description: TDC gains beating the paper's TDC on every seismic figure and passive in 10-30 Hz (pvi-cosim tune-tdc)
    components:
      controller: {parameters: {enabled: true, Mbar_p: 0.45, f_n: 22.0, zeta: 1.5}}
