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
      # The realistic rig, as hammer.yaml (docs/calibration.md "Sensor chain").
      sensor_noise_psd: 1.0e-14  # V2/Hz: 1e-7 V/sqrt(Hz) = 0.01 ug/sqrt(Hz) at 10 V/g
      sensor_hp_hz: 0.0159           # Hz: IEPE discharge time constant 10 s
      conditioning_gain: 1.0
      adc_noise_rms: 0.000534         # V at the converter (1.75 LSB; fit 5.336e-4)
      adc_bits: 16
      noise_seed: 1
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

  levelling:                 # height levelling, as hammer.yaml (docs/levelling.md); the pythonfmu FMU
    fmu: LevellingController
    role: levelling
    parameters:              # gains per case below (pvi-cosim design-levelling, crossover 0.05 Hz)
      v_limit: 1.0          # V, authority of the levelling command
      noise_rms: 1.0e-6        # m, displacement sensor noise
      noise_seed: 1

connections:
  - {from: plant.acc_sensor, to: controller.acc_sensor}
  - {from: controller.V_valve, to: plant.V_valve}
  - {from: plant.x_rel, to: levelling.x_meas}
  - {from: levelling.V_level, to: controller.V_level}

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
              controller.V_valve, controller.Vc_prime, controller.Hhat, controller.u, levelling.V_level]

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
      levelling: {parameters: {enabled: false}}   # valve closed: the gas mass holds the height
  tdc:
    description: TDC with the paper's gains (Mbar' = 0.04, zeta = 1, omega_n = 22 rad/s, L = 1 ms, a = 0.1 Hz)
    components:
      controller: {parameters: {enabled: true}}
      levelling: {parameters: {kp: 1.24, ki: 0.02997, kd: 9.109, f_filter: 0.15}}   # as hammer.yaml's tdc
