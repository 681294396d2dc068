# A bringup graph: the simulated joint under feedback-only control (no model needed).
#   bringup config/sim_graph.yaml --layout composed --duration 20
# Each node may take name, namespace, parameters, params_file (relative to this file) and
# remappings; see hasel_ssm_ros/bringup.py.
layout: isolated
nodes:
  - executable: joint_sim
    parameters: {seed: 1}
  - executable: reference
    parameters: {kind: sine, amplitude_rad: 0.35, frequency_hz: 0.2}
  - executable: pi_feedback
    parameters: {mode: fb, kp: 25000.0, ki: 150000.0}
  - executable: clutch_scheduler
    parameters: {mode: fb}
  - executable: safety_supervisor
    # a demo on a shared machine: watchdogs loose enough that a busy CPU does not trip them
    parameters: {joint_state_timeout_s: 0.5, command_timeout_s: 0.5}
