# Defaults of every node's parameters, in the --params-file format (one section per node;
# units and ranges are in each parameter's descriptor: `ros2 param describe`).  Copy the
# sections you need, e.g.  ros2 run hasel_ssm_ros pi_feedback --ros-args --params-file
# config/nodes.yaml  (recorder needs `bag`, trainer `bag` to do anything).

joint_sim:
  ros__parameters:
    command_timeout_samples: 100
    joint_name: elbow
    joint_params_file: ''
    publish_clock: false
    rate_hz: 1000.0
    seed: 0
    variant: 0

reference:
  ros__parameters:
    amplitude_rad: 0.5235987755982988
    csv_file: ''
    duration_s: 60.0
    frequency_hz: 0.2
    joint_name: elbow
    kind: random
    knot_spacing_s: 2.5
    loop: false
    rate_hz: 1000.0
    seed: 0
    step_period_s: 3.0

excitation:
  ros__parameters:
    amplitude_V: 8000.0
    decay_rate_per_s: 5.6
    duration_s: 90.0
    joint_name: elbow
    knot_spacing_s: 2.0
    rate_hz: 1000.0
    seed: 0
    target_rho: 0.0

feedforward:
  ros__parameters:
    V_max_V: 8000.0
    joint_name: elbow
    model: ''

pi_feedback:
  ros__parameters:
    T_s_s: 0.001
    V_max_V: 8000.0
    dV_max_V: 20.0
    ema_alpha: 0.05
    joint_name: elbow
    ki_V_per_rad_s: 0.0
    kp_V_per_rad: 0.0
    mode: ff+fb

clutch_scheduler:
  ros__parameters:
    T_s_s: 0.001
    eps_V: 300.0
    eps_theta_rad: 0.008726646259971648
    joint_name: elbow
    mode: ff+fb
    tau_cool_s: 0.1
    tau_eng_s: 0.03
    tau_ramp_s: 0.05

safety_supervisor:
  ros__parameters:
    V_max_V: 8000.0
    V_min_V: 0.0
    clock_timeout_s: 0.05
    command_timeout_s: 0.05
    dV_max_V: 20.0
    flood_margin: 15
    flood_window_s: 0.02
    graph_check_period_s: 0.01
    joint_name: elbow
    joint_state_timeout_s: 0.05
    max_angle_step_rad: 0.02
    max_speed_rad_per_s: 10.0
    max_stamp_lead_s: 0.05
    reset: false
    theta_max_rad: 1.2
    theta_min_rad: -1.2
    tick_period_s: 0.001

hardware_bridge:
  ros__parameters:
    bind_port: 0
    device_host: 127.0.0.1
    device_port: 47800
    joint_name: elbow
    poll_period_s: 0.0005

recorder:
  ros__parameters:
    bag: ''
    controller_state: true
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
    V_max_V: 8000.0
    bag: ''
    holdout_fraction: 0.25
    input_topic: muscle_command
    joint_name: elbow
    model: ''
    one_shot: false
    order: 7
    output_topic: joint_states
    output_yaml: ''
    params_node_name: feedforward
    push_timeout_s: 5.0
    retrain: false
    target_node: feedforward
