# The published 14-pouch Peano-HASEL (hasel_ssm_ros.plant.hasel.HaselParams), SI units in every
# key.  Source: the open PH-HASEL model and its measurements (github.com/amrkzp/PH-HASEL-Python,
# parameters.py, geometry/geometry.py, open_loop.py), which lumps the 14 pouches into one pouch
# of 14 L_p and 14 L_e.  Our model is per pouch: per-actuator values are converted below.
# Reproduces its measured 5.5 kV step (5.33 mm, 10-90 % rise ~470 ms): test/test_peano_hasel.py;
# the derivations are in doc/hasel_model.md.  Load with HaselParams.from_dict or
# bench_modeling --hasel-params config/peano_hasel_14.yaml.  These are also the package defaults.
n_pouches: 14          # pouches in series [-] (source: n_pouches)
L_p_m: 9.86e-3         # pouch film length L_p [m] (source: Lp = 9.86 mm per pouch)
L_e_m: 4.94e-3         # electrode length L_e [m] (source: Le = 4.94 mm per pouch)
w_m: 90.25e-3          # pouch and electrode width w [m] (source: w)
t_m: 15.0e-6           # film thickness t [m] (source: t)
eps_r: 3.15            # relative permittivity of the film [-] (source: eps_r)
fill_ratio: 1.0        # liquid cross-section / (L_p - L_e)^2/pi [-] (source: A = (Lp - Le)^2/pi,
                       #   the design fill: round exactly at full zipping) -> alpha0 = 0.2405 rad
load_kg: 0.155         # payload m [kg] (source: m = 155 g)
k_N_per_m: 6414.52     # stiffness k per pouch [N/m] = 14 x 458.18 N/m of the whole actuator
                       #   (source: k, identified; N springs k in series give k/N)
c_N_s_per_m: 60.0      # viscous damping c per pouch [N s/m]: chosen, not in the source in a
                       #   transferable form; the rise time hardly depends on it (RC-limited)
R_ohm: 4.5444e+8       # series resistance R per pouch branch [ohm] = 14 x 3.246e7 ohm of the
                       #   whole actuator (source: identification at 0.2 ms step; its final
                       #   5.56e7 gives a 0.68 s rise here). Per-pouch branches in parallel:
                       #   R_pouch C_pouch = R_lumped (14 C_pouch), the same time constant.
C_par_F: 10.0e-12      # parasitic capacitance per pouch [F]: chosen, not in the source (which
                       #   has C(0) = 0); regularises the RC equation at x = 0
g_m_per_s2: 9.81       # gravity [m/s^2] (source: g)
V_max_V: 8000.0        # maximum voltage [V] (limits.V_MAX_V; not from the source)
pouch_spread: 0.0      # identical pouches, as the lumped source model [-]
pouch_seed: 0          # seed of the spread (unused at spread 0)
