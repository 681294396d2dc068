# The PI feedback node's output. Positions are in output_unit: rad or m (a single muscle).
std_msgs/Header header     # stamp of the joint-state sample that caused it
string joint_name          # the joint (or the single muscle)
string output_unit         # 'rad' or 'm': the unit of theta_filtered and error
float64 theta_filtered     # EMA-filtered measurement theta~ in output_unit
float64 error              # tracking error theta_d - theta~ in output_unit
float64 v_fb_v             # PI feedback voltage V_fb in V
