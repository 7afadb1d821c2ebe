# Hammer blow; native C plant (NativePviPlant) with the Python TDC.
# hammer.yaml's passive and tdc cases with the plant swapped: written here is only what the swap changes,
# the FMU's own variable names. The figures of merit read plant.a_p through map: (a_p: acc_payload).
extends: hammer.yaml
name: hammer_native_plant
description: Hammer blow; native C plant (NativePviPlant) with the Python TDC.

components:
  plant:
    fmu: NativePviPlant      # native C FMU (docs/native.md), built on first use
    map: {V_valve: u_valve_V, x_base: z_base, v_base: dz_base, a_base: ddz_base, F_d: F_dist,
          acc_sensor: acc_meas_V, a_p: acc_payload, v_p: vel_payload, x_p: z_payload, x_rel: z_rel,
          P_chamber: p_chamber, mdot: mdot_in, F_diaphragm: F_membrane, m_gas: m_air}
    parameters: !replace     # PviPlant's names do not exist here
      # The realistic rig of hammer.yaml (docs/calibration.md "Sensor chain"), under the native names:
      # PCB 393B31 noise floor, IEPE high-pass, x1 conditioning gain, the ds1103's 16-bit converter and its noise.
      acc_noise_density: 1.0e-14  # V2/Hz: sensor_noise_psd
      f_hp_sensor: 0.0159         # Hz: sensor_hp_hz
      gain_cond: 1.0              # conditioning_gain
      adc_noise_V: 0.000534       # V: adc_noise_rms
      adc_bits: 16
      noise_seed: 1

connections:
  - {from: plant.acc_meas_V, to: controller.acc_sensor}
  - {from: controller.V_valve, to: plant.u_valve_V}
  - {from: plant.z_rel, to: levelling.x_meas}
  - {from: levelling.V_level, to: controller.V_level}

inputs:
  force: plant.F_dist
  base_displacement: plant.z_base
  base_velocity: plant.dz_base
  base_acceleration: plant.ddz_base

record:
  variables: [plant.acc_payload, plant.vel_payload, plant.z_payload, plant.acc_meas_V, plant.p_chamber, plant.mdot_in,
              controller.V_valve, controller.Vc_prime, controller.Hhat, controller.u, levelling.V_level]

limits: !replace
  plant.p_chamber: [0.0, 2.0e6]   # Pa: a chamber below vacuum or far above supply means the loop diverged
  plant.z_payload: [-0.02, 0.02]  # m: the isolator's stroke

cases: !replace                   # only hammer.yaml's passive and tdc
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
