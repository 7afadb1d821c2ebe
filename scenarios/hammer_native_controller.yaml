# Hammer blow; Python plant with the native C TDC (NativeTdc).
# Identical to hammer.yaml except for the swapped FMU(s) and their variable names.
name: hammer_native_controller
description: Hammer blow; Python plant with the native C TDC (NativeTdc).

components:
  plant:
    fmu: PviPlant            # built-in; or a path to any FMI 2.0 co-simulation .fmu
    role: plant              # checked against docs/interfaces.md before the run
    parameters:
      # The realistic rig, as hammer.yaml (docs/calibration.md "Sensor chain").
      sensor_noise_psd: 1.0e-14  # V2/Hz: 1e-7 V/sqrt(Hz) = 0.01 ug/sqrt(Hz) at 10 V/g
      sensor_hp_hz: 0.0159           # Hz: IEPE discharge time constant 10 s
      conditioning_gain: 1.0
      adc_noise_rms: 0.000534         # V at the converter (1.75 LSB; fit 5.336e-4)
      adc_bits: 16
      noise_seed: 1
  controller:
    fmu: NativeTdc           # native C FMU (docs/native.md), built on first use
    role: controller
    map: {acc_sensor: acc_meas_V, V_level: u_level_V, V_valve: u_valve_V, Hhat: H_hat_V, u: u_dyn_V,
          Vc_prime: u_prime_V, v_est: vel_est, a_est: acc_est, jerk_est: jerk_est}
    parameters:
      M_bar_prime: 0.04      # V/(m/s3), eq. (25)
      zeta_des: 1.0          # eq. (24)
      f_des: 3.50141         # Hz: omega_n = 22 rad/s, as hammer.yaml (docs/findings.md)
      f_leak: 0.1            # Hz, eq. (26)

  levelling:                 # height levelling, as hammer.yaml (docs/levelling.md); the pythonfmu FMU
    fmu: LevellingController
    role: levelling
    parameters:              # gains per case below (pvi-cosim design-levelling, crossover 0.05 Hz)
      v_limit: 1.0          # V, authority of the levelling command
      noise_rms: 1.0e-6        # m, displacement sensor noise
      noise_seed: 1

connections:
  - {from: plant.acc_sensor, to: controller.acc_meas_V}
  - {from: controller.u_valve_V, to: plant.V_valve}
  - {from: plant.x_rel, to: levelling.x_meas}
  - {from: levelling.V_level, to: controller.u_level_V}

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
  order: [levelling, controller, plant]   # levelling samples the height first, as hammer.yaml

record:
  interval: 0.001
  variables: [plant.a_p, plant.v_p, plant.x_p, plant.acc_sensor, plant.P_chamber, plant.mdot,
              controller.u_valve_V, controller.u_prime_V, controller.H_hat_V, controller.u_dyn_V, levelling.V_level]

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
      levelling: {parameters: {enabled: false}}   # valve closed: the gas mass holds the height
  tdc:
    description: TDC with the paper's gains (omega_n = 22 rad/s reading, as hammer.yaml)
    components:
      controller: {parameters: {enabled: true}}
      levelling: {parameters: {kp: 1.24, ki: 0.02997, kd: 9.109, f_filter: 0.15}}   # as hammer.yaml's tdc
