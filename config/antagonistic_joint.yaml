# Simulated antagonistic HASEL-clutch joint (hasel_ssm_ros.plant.joint.JointParams), SI units
# in every key.  These are the package defaults; each value's reasoning is in the JointParams
# docstring.  Both muscles use plant.joint.JOINT_MUSCLE (the earlier 15-pouch HASEL, not
# config/hasel_actuator.yaml) unless overridden here
# with a partial mapping, e.g.  muscle_left: {k_N_per_m: 480.0}
muscle_preload_N: 0.5               # muscle return-spring pretension [N] (threshold ~1.9 kV)
pulley_radius_m: 12.0e-3            # tendon pulley radius r [m]
tendon_stiffness_N_per_m: 2000.0    # tendon + clutch film series stiffness k_t [N/m]
clutch_hold_force_N: 20.0           # holding force of an engaged clutch F_hold [N]
tendon_return_force_N: 0.1          # tendon return spring (takes up slack of a released side) [N]
clutch_engage_time_s: 8.0e-3        # clutch engagement time constant [s]
clutch_release_time_s: 15.0e-3      # clutch release time constant [s]
payload_kg: 0.03                    # payload at the end of the hanging forearm [kg]
payload_arm_m: 0.10                 # payload distance from the pivot [m]
link_inertia_kg_m2: 1.0e-4          # link inertia about the pivot, without payload [kg m^2]
joint_damping_N_m_s_per_rad: 6.0e-3 # viscous joint damping b [N m s/rad]
joint_stiffness_N_m_per_rad: 0.01   # passive joint stiffness k_theta [N m/rad]
joint_friction_N_m: 1.5e-3          # Coulomb friction tau_c [N m] (hysteresis)
friction_velocity_rad_per_s: 0.02   # velocity scale of the smoothed friction [rad/s]
theta_stop_rad: 1.4                 # hard stops at +-theta_stop [rad] (80 deg)
amplifier_time_constant_s: 0.01     # HV amplifier first-order time constant [s]
command_delay_samples: 2            # command transport delay [samples of T_s]
encoder_counts_per_rev: 4096        # 12-bit magnetic encoder
encoder_noise_rad: 5.0e-4           # encoder noise standard deviation [rad]
g_m_per_s2: 9.81                    # gravity [m/s^2]
T_s_s: 1.0e-3                       # sample period [s] (1 kHz)
substeps: 2                         # integration substeps per sample
amplifier_current_limit_A: 2.5e-4   # HV amplifier output current limit [A] (0 disables)
amplifier_bleed_resistance_ohm: 2.0e+8 # bleed of the source-only amplifier [ohm] (0: it sinks)
voltage_play_V: 100.0               # half-width of the voltage play (hysteresis) [V] (0 disables)
