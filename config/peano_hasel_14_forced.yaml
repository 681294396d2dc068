# The 14-pouch Peano-HASEL of config/peano_hasel_14.yaml in its forced recordings (1-7.2 kV sines
# and chirps, 5 s holds, slow cycles; 155 g load, 100 Hz; an open data set, the recordings stay
# outside the repo): HaselParams fields at the top level, the rig (hasel_ssm_ros.plant.muscle.
# MuscleRig) under rig:.  Same pouches and load as the step condition; the constants the
# recordings fix (film constant, stiffness, damping, resistance, fill) fitted to the figures by
# least squares.  Each figure beside the measured one:
#   python -m hasel_ssm_ros.bench.modeling --quick --out results/modeling
# (bench_modeling's last table; test/test_real_muscle.py).  Reasoning: doc/hasel_model.md,
# "The forced condition".  Load with joint_sim -p muscles:=single -p hasel_params_file:=<this>.
n_pouches: 14
L_p_m: 9.86e-3
L_e_m: 4.94e-3
w_m: 90.25e-3
t_m: 15.0e-6
load_kg: 0.155
eps_r: 8.1146          # effective film constant: the holds fix eps_r / t, with the retention
                       #   below taking ~530 V off a rising voltage (BOPP alone: 3.15)
fill_ratio: 0.8261     # a little less liquid than the design fill: the hold curve's bend at 7-8 kV
k_N_per_m: 10509.4     # per pouch (751 N/m for the whole actuator; the step record's fit: 458)
c_N_s_per_m: 9.41      # per pouch; the electrical damping through R dominates
R_ohm: 5.0e+6          # per pouch branch: fast charging (R C ~2 ms), the chirp's resonance
C_par_F: 10.0e-12
g_m_per_s2: 9.81
V_max_V: 8000.0
rig:
  amplifier_time_constant_s: 0.01
  command_delay_samples: 1
  sensor_noise_m: 1.0e-6
  # charge retention in the film (a Prandtl-Ishlinskii operator on the charging voltage):
  # the rate-independent, amplitude-dependent hysteresis of the slow cycles
  retention_half_widths_V: [250.0, 1000.0]
  retention_weights: [0.6276, 0.3724]
  # creep in series with the pouches: 0.04-0.14 mm per 5 s hold
  creep_fractions: [0.125]
  creep_time_constants_s: [3.0]
  # recording-to-recording drift of the stroke (none here; e.g. drift_offset_m: 0.9e-3 is the
  # +0.67..+1.16 mm of the second chirp recording)
  drift_gain: 1.0
  drift_offset_m: 0.0
  drift_gain_per_s: 0.0
  drift_offset_m_per_s: 0.0
