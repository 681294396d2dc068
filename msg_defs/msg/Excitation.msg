# The system-identification input of a joint.
std_msgs/Header header     # stamp of the joint-state sample that caused it
string joint_name          # the joint (or the single muscle)
float64 u_v                # input u in V, signed: > 0 drives the right muscle, < 0 the left
