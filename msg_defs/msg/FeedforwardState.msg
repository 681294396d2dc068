# The feedforward node's output: the desired output and the model's voltage V_ff = g^-1(theta_d).
# Positions are in output_unit: rad (a joint angle) or m (a single muscle's stroke).
std_msgs/Header header     # stamp of the joint-state sample that caused it
string joint_name          # the joint (or the single muscle)
string output_unit         # 'rad' or 'm': the unit of theta_d (and per s of theta_d_dot)
float64 theta_d            # desired output theta_d in output_unit
float64 theta_d_dot        # its rate in output_unit/s (0 for a static model)
float64 v_ff_v             # feedforward voltage V_ff in V
string model_type          # type of the model in force; '' means no model (V_ff = 0)
