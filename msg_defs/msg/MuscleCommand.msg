# Voltages and clutch states of a joint's muscles: the clutch scheduler's request
# (muscle_request) and the safety supervisor's output (muscle_command, the only topic the
# plant obeys). Antagonistic layout: name = [<joint>_right, <joint>_left] and every array
# has 2 entries; one muscle on a load (muscles: single): name = [<joint>], voltage_v has 1
# entry, clutch_engaged and ramp_gain are empty (no clutch).
std_msgs/Header header     # stamp of the joint-state sample that caused this command
string[] name              # muscle names, in the order of the arrays
float64[] voltage_v        # muscle voltage V in V, one per name
bool[] clutch_engaged      # electrostatic clutch engaged (true) or released (false)
float64[] ramp_gain        # clutch scheduler's ramp gain in [0, 1] (0 when not ramping)
