# hammer_native_full.yaml with the native C plant run through its Model Exchange interface: the same C
# equations integrated by CVode over each 1 ms communication interval (docs/model-exchange.md), the
# sensor chain sampled at the plant's time events every T_sample = 1 ms. Everything else is
# hammer_native_full.yaml's; tests keep the two equal but for the plant's interface and solver.
name: hammer_native_me
description: Hammer blow; native C plant (polytropic chamber, Dahl hysteresis) as a Model Exchange FMU under CVode; passive vs. TDC.

components:
  plant:
    fmu: NativePviPlant      # native C FMU (docs/native.md), built on first use
    interface: model-exchange  # the same FMU's ME interface, integrated by pvi-cosim
    solver: {method: cvode, rtol: 1.0e-6}   # CVode (BDF); atol = rtol x the states' nominal values
    role: plant              # checked against docs/interfaces.md before the run
    map: {V_valve: u_valve_V, x_base: z_base, v_base: dz_base, a_base: ddz_base, F_d: F_dist,
          acc_sensor: acc_meas_V, a_p: acc_payload, v_p: vel_payload, x_p: z_payload, x_rel: z_rel,
          P_chamber: p_chamber, mdot: mdot_in, F_diaphragm: F_membrane, m_gas: m_air}
    parameters:
      # The realistic rig of hammer.yaml (docs/calibration.md "Sensor chain"), under the native names:
      # PCB 393B31 noise floor, IEPE high-pass, x1 conditioning gain, the ds1103's 16-bit converter and its noise.
      acc_noise_density: 1.0e-14  # V2/Hz: sensor_noise_psd
      f_hp_sensor: 0.0159         # Hz: sensor_hp_hz
      gain_cond: 1.0              # conditioning_gain
      adc_noise_V: 0.000534       # V: adc_noise_rms
      adc_bits: 16
      noise_seed: 1
      polytropic_chamber: true  # nonlinear_chamber of PviPlant
      F_hyst: 5.0               # N: hyst_force
      k_hyst: 1.0e5             # N/m: hyst_stiffness
  controller:
    fmu: TdcController
    role: controller
    parameters:
      Mbar_p: 0.04           # V/(m/s3), eq. (25)
      zeta: 1.0              # eq. (24)
      f_n: 3.50141           # Hz: omega_n = 22 rad/s, as hammer.yaml (docs/findings.md)
      a_leak: 0.1            # Hz, eq. (26)

  levelling:                 # height levelling, as hammer.yaml (docs/levelling.md); the pythonfmu FMU
    fmu: LevellingController
    role: levelling
    parameters:              # gains per case below (pvi-cosim design-levelling, crossover 0.05 Hz)
      v_limit: 1.0          # V, authority of the levelling command
      noise_rms: 1.0e-6        # m, displacement sensor noise
      noise_seed: 1

connections:
  - {from: plant.acc_meas_V, to: controller.acc_sensor}
  - {from: controller.V_valve, to: plant.u_valve_V}
  - {from: plant.z_rel, to: levelling.x_meas}
  - {from: levelling.V_level, to: controller.V_level}

disturbances:
  blow:
    kind: hammer
    amplitude: -200.0        # N, downward
    width: 0.008             # s, half-sine
    times: [1.0]

inputs:
  force: plant.F_dist
  base_displacement: plant.z_base
  base_velocity: plant.dz_base
  base_acceleration: plant.ddz_base

experiment:
  start: 0.0
  stop: 8.0
  step: 0.001                # L = 1 ms, the controller's sampling period
  algorithm: sampled         # controller samples at t_k, plant advances holding its output
  order: [levelling, controller, plant]   # levelling samples the height first, as hammer.yaml

record:
  interval: 0.001
  variables: [plant.acc_payload, plant.vel_payload, plant.z_payload, plant.acc_meas_V, plant.p_chamber, plant.mdot_in,
              controller.V_valve, controller.Vc_prime, controller.Hhat, controller.u, levelling.V_level]

limits:
  plant.p_chamber: [0.0, 2.0e6]   # Pa: a chamber below vacuum or far above supply means the loop diverged
  plant.z_payload: [-0.02, 0.02]  # m: the isolator's stroke

saturation:                       # as hammer.yaml
  controller.V_valve: {limit: 10.0, max_fraction: 0.2, window: 1.0}

analysis:                    # hammer.yaml uses the defaults (plant.a_p, ...); here the FMUs' own names
  settling_signal: plant.acc_payload
  payload_acceleration: plant.acc_payload
  tde:
    hhat: controller.Hhat
    vc_prime: controller.Vc_prime
    acceleration: plant.acc_payload
    mbar_p: controller.Mbar_p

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
