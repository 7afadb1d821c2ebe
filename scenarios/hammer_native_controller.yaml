# Hammer blow; Python plant with the native C TDC (NativeTdc).
# Identical to hammer.yaml except for the swapped FMU(s) and their variable names.
name: hammer_native_controller
description: Hammer blow; Python plant with the native C TDC (NativeTdc).

components:
  plant:
    fmu: PviPlant            # built-in; or a path to any FMI 2.0 co-simulation .fmu
    role: plant              # checked against docs/interfaces.md before the run
    parameters: {}
  controller:
    fmu: NativeTdc           # native C FMU (docs/native.md), built on first use
    role: controller
    map: {acc_sensor: acc_meas_V, V_valve: u_valve_V, Hhat: H_hat_V, u: u_dyn_V, Vc_prime: u_prime_V,
          v_est: vel_est, a_est: acc_est, jerk_est: jerk_est}
    parameters:
      M_bar_prime: 0.04      # V/(m/s3), eq. (25)
      zeta_des: 1.0          # eq. (24)
      f_des: 3.50141         # Hz: omega_n = 22 rad/s, as hammer.yaml (docs/findings.md)
      f_leak: 0.1            # Hz, eq. (26)

connections:
  - {from: plant.acc_sensor, to: controller.acc_meas_V}
  - {from: controller.u_valve_V, to: plant.V_valve}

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
              controller.u_valve_V, controller.u_prime_V, controller.H_hat_V, controller.u_dyn_V]

limits:
  plant.P_chamber: [0.0, 2.0e6]   # Pa: a chamber below vacuum or far above supply means the loop diverged
  plant.x_p: [-0.02, 0.02]        # m: the isolator's stroke

saturation:                       # as hammer.yaml, under the native controller's name
  controller.u_valve_V: {limit: 10.0, max_fraction: 0.2, window: 1.0}

analysis:                    # hammer.yaml uses the defaults (plant.a_p, ...); here the FMUs' own names
  settling_signal: plant.a_p
  payload_acceleration: plant.a_p
  tde:
    hhat: controller.H_hat_V
    vc_prime: controller.u_prime_V
    acceleration: plant.a_p
    mbar_p: controller.M_bar_prime

cases:
  passive:
    description: controller off, the pneumatic spring alone
    components:
      controller: {parameters: {enabled: false}}
  tdc:
    description: TDC with the paper's gains (omega_n = 22 rad/s reading, as hammer.yaml)
    components:
      controller: {parameters: {enabled: true}}
