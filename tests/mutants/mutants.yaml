# Plausible bugs the suite must catch (docs/testing.md, "Mutants"). `make mutants` plants each one in
# a copy of the checkout and runs its `tests`, which must fail. `old` must occur exactly once in
# `file`: when a rewrite moves it, update the anchor here (the run refuses a stale mutant).
# `fast: true` marks the CI subset (`make mutants-fast`).

- id: zeta-squared-law
  file: fmus/tdc_controller/tdc_law.py
  old: "u = p.Mbar_p * (-2.0 * p.zeta * w_n * a - w_n * w_n * v)"
  new: "u = p.Mbar_p * (-2.0 * p.zeta * p.zeta * w_n * a - w_n * w_n * v)"
  why: K_D = 2 zeta^2 w_n instead of 2 zeta w_n in the Python TDC law (equal at zeta = 1)
  fast: true
  tests:
    - tests/physics/test_controller.py::test_law_hand_computed_at_zeta_one_half
    - tests/physics/test_controller.py::test_closed_loop_follows_desired_dynamics_at_other_damping

- id: zeta-squared-native
  file: fmus/native/native_tdc.c
  old: "double u = Mbar * (-2.0 * zeta * w_n * a - w_n * w_n * v);"
  new: "double u = Mbar * (-2.0 * zeta * zeta * w_n * a - w_n * w_n * v);"
  why: the same gain bug in the native C TDC
  tests:
    - tests/toolchain/test_native.py::test_native_tdc_hand_sequence_at_zeta_one_half

- id: zeta-squared-stability
  file: pvi_cosim/analysis/stability.py
  old: "return 2.0 * zeta * w_n, w_n * w_n"
  new: "return 2.0 * zeta * zeta * w_n, w_n * w_n"
  why: the stability analysis with 2 zeta^2 w_n
  fast: true
  tests:
    - tests/analysis/test_stability.py::test_spectral_radius_is_the_hand_loops_at_other_damping

- id: inverse-transmissibility
  file: pvi_cosim/analysis/spectra.py
  old: "return f, g_sp / g_ss"
  new: "return f, g_ss / g_sp"
  why: 1/T in the H1 estimator
  fast: true
  tests:
    - tests/analysis/test_analysis.py::test_transmissibility_recovers_known_system_away_from_resonance
    - tests/app/test_cli.py::test_passive_transmissibility_metrics_are_the_analytic_ones

- id: metrics-swap-base-payload
  file: pvi_cosim/analysis/figures.py
  old: "base, payload = cols[\"base_acceleration\"][keep], cols[cfg.payload_acceleration][keep]"
  new: "payload, base = cols[\"base_acceleration\"][keep], cols[cfg.payload_acceleration][keep]"
  why: the runner's transmissibility metric with base and payload swapped (metrics.json reads 1/T)
  tests:
    - tests/app/test_cli.py::test_passive_transmissibility_metrics_are_the_analytic_ones

- id: libcosim-drops-disturbance
  file: pvi_cosim/engines/libcosim.py
  old: "buf[:] = table[k]"
  new: "buf[:] = table[0]"
  why: the libcosim engine feeds the disturbance inputs' first value forever (the blow never arrives)
  tests:
    - tests/engines/test_libcosim.py::test_cli_engine_libcosim

- id: plant-damping-2pct
  file: fmus/pvi_plant/pvi_plant_model.py
  old: "self.cd = float(p[\"c_d\"])"
  new: "self.cd = 1.02 * float(p[\"c_d\"])"
  why: c_d x 1.02 in the Python plant
  fast: true
  tests:
    - tests/physics/test_plant.py::test_free_decay_damping_ratio

- id: native-plant-damping-2pct
  file: fmus/native/native_pvi_plant.c
  old: "s->cd = r[R_c_membrane];"
  new: "s->cd = 1.02 * r[R_c_membrane];"
  why: c_d x 1.02 in the native C plant
  tests:
    - tests/toolchain/test_native.py::test_native_plant_is_the_exact_passive_response

- id: plant-isothermal-stiffness
  file: fmus/pvi_plant/pvi_plant_model.py
  old: "self.Bp = self.n * self.Ap * self.P0 / self.Vt"
  new: "self.Bp = self.Ap * self.P0 / self.Vt"
  why: the chamber's polytropic exponent dropped (isothermal stiffness)
  fast: true
  tests:
    - tests/physics/test_plant.py::test_pneumatic_natural_frequency

- id: adc-truncates
  file: fmus/pvi_plant/pvi_plant_model.py
  old: "c = round(y / self.lsb) if"
  new: "c = int(y / self.lsb) if"
  why: the accelerometer's ADC truncates instead of rounding
  fast: true
  tests:
    - tests/physics/test_plant.py::test_accelerometer_quantization

- id: valve-inversion-sign
  file: fmus/tdc_controller/tdc_law.py
  old: "vc = vp + r * (vp - vp_prev)"
  new: "vc = vp - r * (vp - vp_prev)"
  why: a sign flip in the valve inversion V_c = (tau s + 1) V'_c
  fast: true
  tests:
    - tests/physics/test_controller.py::test_law_hand_computed

- id: tde-sign
  file: fmus/tdc_controller/tdc_law.py
  old: "hhat = vp_prev - p.Mbar_p * j"
  new: "hhat = vp_prev + p.Mbar_p * j"
  why: the time-delay estimate adds the jerk term instead of subtracting it
  fast: true
  tests:
    - tests/physics/test_controller.py::test_law_hand_computed

- id: leak-doubled
  file: fmus/tdc_controller/tdc_law.py
  old: "half_aL = math.pi * p.a_leak * L"
  new: "half_aL = 2.0 * math.pi * p.a_leak * L"
  why: the leaky integrator's corner taken as a L instead of a L / 2 in the Tustin form
  fast: true
  tests:
    - tests/physics/test_controller.py::test_first_sample_has_no_spike_and_leaky_tustin

- id: stability-inversion-sign
  file: pvi_cosim/analysis/stability.py
  old: "vc_k = (1.0 + rho) * vp_k - rho * unit[ivp]"
  new: "vc_k = (1.0 - rho) * vp_k + rho * unit[ivp]"
  why: the sampled-loop matrix with the valve inversion's sign flipped
  fast: true
  tests:
    - tests/analysis/test_stability.py::test_stable_range_at_1ms_is_the_hand_loops

- id: master-sampled-as-jacobi
  file: pvi_cosim/cosim/algorithms.py
  old: "return [(op, i) for i in range(n_units) for op in (INPUTS, STEP, OUTPUTS)]"
  new: "return [(op, i) for op in (INPUTS, STEP, OUTPUTS) for i in range(n_units)]"
  why: a one-step extra delay in the master (the sampled loop steps on last step's commands)
  fast: true
  tests:
    - tests/cosim/test_master.py::test_sampled_loop_matches_hand_sequence

- id: master-signal-one-step-late
  file: pvi_cosim/cosim/plan.py
  old: "else np.ascontiguousarray(signals[name], dtype=float)"
  new: "else np.ascontiguousarray(np.concatenate([[0.0], np.asarray(signals[name], dtype=float)[:-1]]))"
  why: the master feeds the external signals one step late
  fast: true
  tests:
    - tests/cosim/test_master.py::test_zoh_timing_of_external_signal

- id: kernel-skips-last-chunk
  file: pvi_cosim/cosim/kernel/__init__.py
  old: "        while struct.k < k_end:"
  new: "        while struct.k + CHUNK <= k_end:"
  why: the C kernel's driver stops before the last, partial chunk
  fast: true
  tests:
    - tests/cosim/test_kernel.py::test_test_fmus_loop

- id: recorder-drops-last-row
  file: pvi_cosim/cosim/observers/recorder.py
  old: "n = self.rows\n"
  new: "n = self.rows - 1\n"
  why: the recorder's result loses the last communication point
  fast: true
  tests:
    - tests/cosim/test_master.py::test_sampled_loop_matches_hand_sequence

- id: hammer-window-too-wide
  file: pvi_cosim/signals/sources.py
  old: "lo = np.maximum(t, ti)"
  new: "lo = np.maximum(t - dt, ti)"
  why: the hammer's step average integrates over [t_k - dt, t_k + dt] (twice the impulse, a step early)
  fast: true
  tests:
    - tests/signals/test_signals.py::test_hammer_step_average_delivers_exact_impulse_for_short_offgrid_pulses
    - tests/app/test_cli.py::test_passive_hammer_response_is_the_hammer_physics

- id: settling-not-interpolated
  file: pvi_cosim/analysis/spectra.py
  old: "return float(ta[k] + s * (ta[k + 1] - ta[k]) - event_time)"
  new: "return float(ta[k + 1] - event_time)"
  why: the settling time quantised to the next sample (no interpolation of the band crossing)
  tests:
    - tests/analysis/test_analysis.py::test_settling_time_of_decaying_sinusoid
    - tests/app/test_cli.py::test_settling_times_are_the_plain_loops_on_the_idealised_rig

- id: ssp-inputs-not-shifted
  file: pvi_cosim/io/ssp_export.py
  old: "return lambda t: float(values[min(round((t - start) / step) + 1, n - 1)])"
  new: "return lambda t: float(values[min(round((t - start) / step), n - 1)])"
  why: the disturbances given to fmpy's SSP master one step late (its connectors lag a step)
  tests:
    - tests/io/test_ssp.py::test_passive_case_binds_enabled_false_as_a_python_bool

- id: lean-do-step-arguments-swapped
  file: pvi_cosim/toolchain/lean/pvilean.c
  old: "PyFloat_FromDouble(currentCommunicationPoint),\n                          PyFloat_FromDouble(communicationStepSize)}"
  new: "PyFloat_FromDouble(communicationStepSize),\n                          PyFloat_FromDouble(currentCommunicationPoint)}"
  why: the lean export layer passes (step size, time) to the slave's do_step instead of (time, step size)
  tests:
    - tests/toolchain/test_lean_layer.py::test_both_layers_give_byte_identical_hammer_csvs

- id: container-input-not-held
  file: pvi_cosim/io/container.py
  old: "times = np.repeat(t, 2)[1:]"
  new: "times = np.repeat(t, 2)[:-1] + (t[1] - t[0])"
  why: the container FMU's input table a step late (signal[k-1] held over [t_k, t_k+1))
  tests:
    - tests/io/test_ssp.py::test_passive_container_fmu_is_the_exact_passive_response

- id: container-initial-outputs-not-passed
  file: pvi_cosim/toolchain/container/pvicontainer.c
  old: "fmi2Status s = get_outputs(c, &c->inner[c->order[k]]);"
  new: "fmi2Status s = fmi2OK;"
  why: the container's first step sees the inner outputs' start values, not the initial outputs (what fmpy's runtime did)
  tests:
    - "tests/io/test_container.py::test_container_equals_our_master_bit_for_bit[hammer-sampled-2]"

- id: shim-reads-host-python-variables
  file: pvi_cosim/toolchain/shim/pvishim.c
  old: "py.PyConfig_InitIsolatedConfig(&config);"
  new: "py.PyConfig_InitIsolatedConfig(&config); config.isolated = 0; config.use_environment = 1;"
  why: the embedded Python reads the host's PYTHONPATH again (a broken encodings there aborts the host)
  tests:
    - "tests/toolchain/test_c_host.py::test_host_python_variables_are_ignored[PYTHONPATH]"
