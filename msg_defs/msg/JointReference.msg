# One sample of the desired output (the reference set-point stream). Positions are in
# output_unit: rad (a joint angle) or m (a single muscle's stroke).
std_msgs/Header header     # the reference's own sample time
string joint_name          # the joint (or the single muscle)
string output_unit         # 'rad' or 'm'
float64 position           # desired output theta_d in output_unit
float64 velocity           # its rate theta_d_dot in output_unit/s (0 for a set point)
