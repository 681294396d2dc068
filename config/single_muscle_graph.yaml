# One simulated Peano-HASEL (the package's default HaselParams, config/peano_hasel_14.yaml)
# tracking a random stroke reference of 3 +- 2 mm with the inverse-SM feedforward and the PI:
#   bringup config/single_muscle_graph.yaml --params-file FEEDFORWARD_YAML --duration 40
# FEEDFORWARD_YAML is the params file the trainer wrote (README, "One muscle on a bench").
# The PI gains are bench_rig's, tuned for ff+fb on the simulated muscle.
layout: composed
params_file: single_muscle.yaml
nodes:
  - executable: joint_sim
    parameters: {seed: 1}
  - executable: reference
    parameters: {kind: random, offset_m: 0.003, amplitude_m: 0.002, knot_spacing_s: 2.5,
                 duration_s: 600.0}
  - executable: feedforward
  - executable: pi_feedback
    parameters: {mode: ff+fb, kp: 2.37e+6, ki: 2.05e+7, ema_alpha: 0.2}
  - executable: clutch_scheduler
    parameters: {mode: ff+fb}
  - executable: safety_supervisor
    # a demo on a shared machine: watchdogs loose enough that a busy CPU does not trip them
    parameters: {joint_state_timeout_s: 0.5, command_timeout_s: 0.5}
