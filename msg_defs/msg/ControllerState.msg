# One control-loop record per sample (the package's own record type; written to bags through
# rosbags' typestore, never sent on the control path). Angles in rad, voltages in V.
std_msgs/Header header          # stamp of this record
builtin_interfaces/Time source_stamp  # stamp of the joint-state sample that caused it
float64 theta_d_rad             # desired joint angle theta_d
float64 theta_rad               # measured joint angle theta
float64 theta_filtered_rad      # EMA-filtered measurement theta~
float64 v_ff_v                  # feedforward V_ff = g^-1(theta_d)
float64 v_fb_v                  # PI feedback V_fb
float64 v_right_v               # voltage applied to the right muscle
float64 v_left_v                # voltage applied to the left muscle
uint8 clutch_right              # 0 released, 1 engaged
uint8 clutch_left               # 0 released, 1 engaged
string mode                     # 'ff', 'fb' or 'ff+fb'
