# Defaults of every node's parameters, in the --params-file format: one section per node and,
# first, the shared ones in `/**:`, which every node under any namespace reads (a node takes
# those it declares).  Units, ranges and read-only flags are in each parameter's descriptor
# (`ros2 param describe`, doc/parameters.md).  E.g.
#   ros2 run hasel_ssm_ros pi_feedback --ros-args --params-file config/nodes.yaml
# (recorder needs `bag`, trainer `bag` to do anything).  Change a shared limit once, in the
# `/**:` section, and give that section to every node: pi_feedback's anti-windup assumes the
# safety supervisor's voltage_max_v and voltage_step_max_v, and the supervisor refuses to run when they differ.
# A node's own section beats `-p` and launch parameter dicts (rcl precedence): a file given to
# every node of a graph (bringup's params_file, the launch file's) should hold `/**:` only.

/**:
  ros__parameters:
    joint_name: elbow
    muscles: antagonistic
    output_unit: rad
    sample_period_s: 0.001
    tau_cool_s: 0.1
    tau_eng_s: 0.03
    voltage_max_v: 8000.0
    voltage_step_max_v: 20.0

joint_sim:
  ros__parameters:
    command_timeout_samples: 100
    hasel_params_file: ''
    joint_params_file: ''
    lock_memory: false
    publish_clock: false
    rate_hz: 1000.0
    realtime_priority: 0
    seed: 0
    variant: 0

reference:
  ros__parameters:
    amplitude_m: 0.002
    amplitude_rad: 0.5235987755982988
    csv_file: ''
    duration_s: 60.0
    frequency_hz: 0.2
    kind: random
    knot_spacing_s: 2.5
    lock_memory: false
    loop: false
    max_speed_m_per_s: 0.5
    max_speed_rad_per_s: 10.0
    offset_m: 0.0025
    offset_rad: 0.0
    rate_hz: 1000.0
    realtime_priority: 0
    s_max_m: 0.03
    s_min_m: -0.002
    seed: 0
    step_period_s: 3.0
    theta_max_rad: 1.2
    theta_min_rad: -1.2

excitation:
  ros__parameters:
    amplitude_v: 8000.0
    decay_rate_per_s: 5.6
    duration_s: 90.0
    knot_spacing_s: 2.0
    lock_memory: false
    program: protocol
    rate_hz: 1000.0
    realtime_priority: 0
    seed: 0
    target_rho: 0.0

feedforward:
  ros__parameters:
    lock_memory: false
    model: ''
    realtime_priority: 0

pi_feedback:
  ros__parameters:
    ema_alpha: 0.05
    ki: 0.0
    kp: 0.0
    lock_memory: false
    mode: ff+fb
    realtime_priority: 0

clutch_scheduler:
  ros__parameters:
    dead_zone_v: 300.0
    eps_theta_rad: 0.008726646259971648
    lock_memory: false
    mode: ff+fb
    realtime_priority: 0
    tau_ramp_s: 0.05

safety_supervisor:
  ros__parameters:
    autostart: true
    clock_timeout_s: 0.05
    command_timeout_s: 0.05
    fault_hold_s: 0.25
    flood_margin: 15
    flood_window_s: 0.02
    graph_check_period_s: 0.01
    joint_state_timeout_s: 0.05
    limits_peer: pi_feedback
    lock_memory: false
    max_angle_step_rad: 0.02
    max_speed_rad_per_s: 10.0
    max_speed_m_per_s: 0.5
    max_stamp_lead_s: 0.05
    max_step_m: 0.002
    mode: ''
    realtime_priority: 0
    s_max_m: 0.03
    s_min_m: -0.002
    theta_max_rad: 1.2
    theta_min_rad: -1.2
    tick_period_s: 0.001
    voltage_min_v: 0.0

hardware_bridge:
  ros__parameters:
    allow_unauthenticated_link: false
    autostart: true
    bind_port: 0
    device_host: 127.0.0.1
    device_key_file: ''
    device_port: 47800
    diagnostics_period_s: 1.0
    hello_timeout_s: 1.0
    link_timeout_s: 0.1
    lock_memory: false
    poll_period_s: 0.0005
    realtime_priority: 0

recorder:
  ros__parameters:
    bag: ''
    controller_state: true
    exit_on_write_error: true
    mode: ''
    queue_depth: 10000
    storage: mcap
    topics:
    - joint_states
    - reference
    - feedforward
    - feedback
    - excitation
    - muscle_request
    - muscle_command

trainer:
  ros__parameters:
    bag: ''
    holdout_fraction: 0.25
    input_topic: muscle_command
    model: ''
    model_type: slow_manifold
    one_shot: false
    order: auto
    output_topic: joint_states
    output_yaml: ''
    params_node_name: /**/feedforward
    push_timeout_s: 5.0
    target_node: feedforward
    voltage_min_v: 0.0
