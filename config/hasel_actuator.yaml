# Analytic N-pouch HASEL actuator (hasel_ssm_ros.plant.hasel.HaselParams), SI units in every
# key.  These are the package defaults: the calibrated 14-pouch Peano-HASEL of
# config/peano_hasel_14.yaml (which gives each value's source); reasoning in doc/hasel_model.md.
# The antagonistic joint's muscles are not these (plant.joint.JOINT_MUSCLE).
# Load with: bench_modeling --hasel-params config/hasel_actuator.yaml
n_pouches: 14          # pouches in series
L_p_m: 9.86e-3         # pouch film length L_p [m]
L_e_m: 4.94e-3         # electrode length L_e [m]
w_m: 90.25e-3          # pouch width w [m]
t_m: 15.0e-6           # film thickness t [m]
eps_r: 3.15            # relative permittivity of the film [-]
fill_ratio: 1.0        # liquid cross-section over the design fill (L_p - L_e)^2/pi [-]
load_kg: 0.155         # payload m [kg]
k_N_per_m: 6414.52     # stiffness k per pouch [N/m] (14 x 458.18 for the whole actuator)
c_N_s_per_m: 60.0      # viscous damping c per pouch [N s/m]
R_ohm: 4.5444e+8       # series resistance R per pouch [ohm] (14 x 3.246e7 for the whole)
C_par_F: 10.0e-12      # parasitic capacitance [F]
g_m_per_s2: 9.81       # gravity [m/s^2]
V_max_V: 8000.0        # maximum voltage [V]
pouch_spread: 0.0      # relative manufacturing spread of L_p and k [-]
pouch_seed: 0          # seed of that spread
