# Hammer blow; native C plant and native C TDC.
# hammer_native_plant.yaml with the controller swapped as in hammer_native_controller.yaml: written here
# is only what that swap changes (M̄' is a parameter, not a role variable: analysis.tde.mbar_p names it).
extends: hammer_native_plant.yaml
name: hammer_native
description: Hammer blow; native C plant and native C TDC.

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
  - {from: plant.acc_meas_V, to: controller.acc_meas_V}
  - {from: controller.u_valve_V, to: plant.u_valve_V}
  - {from: plant.z_rel, to: levelling.x_meas}
  - {from: levelling.V_level, to: controller.u_level_V}

record:
  variables: [plant.acc_payload, plant.vel_payload, plant.z_payload, plant.acc_meas_V, plant.p_chamber, plant.mdot_in,
              controller.u_valve_V, controller.u_prime_V, controller.H_hat_V, controller.u_dyn_V, levelling.V_level]

saturation: !replace              # as hammer.yaml, under the native controller's name
  controller.u_valve_V: {limit: 10.0, max_fraction: 0.2, window: 1.0}

analysis:
  tde: {mbar_p: controller.M_bar_prime}
