# Analytic N-pouch HASEL actuator (hasel_ssm_ros.plant.hasel.HaselParams), SI units in every
# key. These are the package defaults; each value's source is in doc/hasel_model.md.
# Load with: bench_modeling --hasel-params config/hasel_actuator.yaml
n_pouches: 15          # pouches in series, as the paper's experimental actuator
L_p_m: 9.9e-3          # pouch film length L_p [m]
L_e_m: 4.9e-3          # electrode length L_e [m]
w_m: 90.0e-3           # pouch width w [m]
t_m: 15.0e-6           # film thickness t [m]
eps_r: 3.15            # relative permittivity of the film [-]
alpha0_rad: 0.7        # unzipped half-angle alpha0 [rad] (fixes the liquid area A)
load_kg: 0.155         # payload m [kg]
k_N_per_m: 458.0       # stiffness k per pouch [N/m]
c_N_s_per_m: 60.0      # viscous damping c per pouch [N s/m]
R_ohm: 5.6e+7          # series resistance R [ohm]
C_par_F: 10.0e-12      # parasitic capacitance [F]
g_m_per_s2: 9.81       # gravity [m/s^2]
V_max_V: 8000.0        # maximum voltage [V]
pouch_spread: 0.0      # relative manufacturing spread of L_p and k [-]
pouch_seed: 0          # seed of that spread
