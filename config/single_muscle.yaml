# The shared parameters of one muscle on a bench (the /**: section every node reads): the
# single-muscle layout, its name in the messages and the stroke in m.  Give it to every node:
#   ros2 run hasel_ssm_ros pi_feedback --ros-args --params-file config/single_muscle.yaml ...
# and to the trainer (then its params file carries output_unit m).  voltage_max_v etc. keep the
# defaults of config/nodes.yaml unless set here.
/**:
  ros__parameters:
    joint_name: hasel
    muscles: single
    output_unit: m
