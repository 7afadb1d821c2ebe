# Hammer blow; Python plant with the native C TDC (NativeTdc).
# hammer.yaml's passive and tdc cases with the controller swapped: written here is only what the swap
# changes, the FMU's own variable names. The TDE error reads controller.Hhat and controller.Vc_prime
# through map:; M̄' is a parameter, not a role variable, so analysis.tde.mbar_p names it.
extends: hammer.yaml
name: hammer_native_controller
description: Hammer blow; Python plant with the native C TDC (NativeTdc).

components:
  controller:
    fmu: NativeTdc           # native C FMU (docs/native.md), built on first use
    map: {acc_sensor: acc_meas_V, V_level: u_level_V, V_valve: u_valve_V, Hhat: H_hat_V, u: u_dyn_V,
          Vc_prime: u_prime_V, v_est: vel_est, a_est: acc_est, jerk_est: jerk_est}
    parameters: !replace     # TdcController's names do not exist here
      M_bar_prime: 0.04      # V/(m/s3), eq. (25)
      zeta_des: 1.0          # eq. (24)
      f_des: 3.50141         # Hz: omega_n = 22 rad/s, as hammer.yaml (docs/findings.md)
      f_leak: 0.1            # Hz, eq. (26)

connections:
  - {from: plant.acc_sensor, to: controller.acc_meas_V}
  - {from: controller.u_valve_V, to: plant.V_valve}
  - {from: plant.x_rel, to: levelling.x_meas}
  - {from: levelling.V_level, to: controller.u_level_V}

record:
  variables: [plant.a_p, plant.v_p, plant.x_p, plant.acc_sensor, plant.P_chamber, plant.mdot,
              controller.u_valve_V, controller.u_prime_V, controller.H_hat_V, controller.u_dyn_V, levelling.V_level]

saturation: !replace              # as hammer.yaml, under the native controller's name
  controller.u_valve_V: {limit: 10.0, max_fraction: 0.2, window: 1.0}

analysis:
  tde: {mbar_p: controller.M_bar_prime}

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
