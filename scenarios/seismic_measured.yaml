# seismic.yaml driven by a "measured" ground record instead of its synthetic source: the base
# acceleration comes from records/ground_measured.mf4 (ASAM MDF 4, as ControlDesk writes it), channel
# ground.acc, 500 Hz float32, in m/s2, resampled onto the 1 kHz grid and integrated to velocity and
# displacement (kind: record, docs/signals.md). The file is SYNTHETIC (its header says so): seismic.yaml's
# own seeded ground motion, decimated and stored by
#   python -m pvi_cosim.io.synthetic_record scenarios/seismic.yaml -o scenarios/records/ground_measured.mf4
# so the two scenarios' transmissibilities can be compared (docs/scenarios.md has the numbers).
name: seismic_measured
description: The seismic experiment on a recorded (synthetic) floor acceleration from an MF4 file; passive vs. TDC.
components:
  plant:
    fmu: PviPlant            # built-in; or a path to any FMI 2.0 co-simulation .fmu
    role: plant              # checked against docs/interfaces.md before the run
    parameters:
      # The realistic rig (docs/calibration.md "Sensor chain", pvi_cosim/design/rig.py): PCB 393B31 noise floor,
      # IEPE high-pass, x100 conditioning gain in front of the ds1103's 16-bit +-10 V converter,
      # the converter noise calibrated to the paper's TDE error under seismic input (pvi-cosim calibrate-noise).
      sensor_noise_psd: 1.0e-14  # V2/Hz: 1e-7 V/sqrt(Hz) = 0.01 ug/sqrt(Hz) at 10 V/g
      sensor_hp_hz: 0.0159           # Hz: IEPE discharge time constant 10 s
      conditioning_gain: 100.0
      adc_noise_rms: 0.000534         # V at the converter (1.75 LSB; fit 5.336e-4)
      adc_bits: 16
      noise_seed: 1
  controller:
    fmu: TdcController
    role: controller
    parameters:
      Mbar_p: 0.04           # V/(m/s3), eq. (25)
      zeta: 1.0              # eq. (24)
      f_n: 3.50141           # Hz: omega_n = 22 rad/s, our reading of eq. (24) "omega_n = 22 Hz"
                             # (docs/findings.md); case tdc_literal runs 22 Hz as printed
      a_leak: 0.1            # Hz, eq. (26)
  levelling:                 # height levelling (docs/levelling.md): a slow loop on the payload height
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
  ground:
    kind: record             # a measured acceleration: CSV, MAT, MF4 or Parquet, by extension
    path: records/ground_measured.mf4
    accel_column: ground.acc # the channel, by name; the file's other channels are not read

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
  order: [levelling, controller, plant]   # levelling samples x_rel(t_k) first

record:
  interval: 0.001
  variables: [plant.a_p, plant.v_p, plant.x_p, plant.acc_sensor, plant.P_chamber, plant.mdot,
              controller.V_valve, controller.Vc_prime, controller.Hhat, controller.u, levelling.V_level]

analysis:
  # The record's anti-aliasing (decimation to 500 Hz) leaves no ground motion above ~200 Hz; |T| there
  # is payload noise over nothing, so the peak is sought below (the band figures are unaffected).
  peak_f_max: 200.0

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
      levelling: {parameters: {kp: 1.24, ki: 0.02997, kd: 9.109, f_filter: 0.15}}
