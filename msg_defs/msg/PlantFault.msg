# A fault the plant reports (hardware_bridge -> safety_supervisor, which trips on it).
std_msgs/Header header     # when the fault was read from the device
string[] faults            # fault names, for example ['ESTOP', 'OVER_VOLTAGE']
uint32 device_status       # the device's raw status bits (0 when unknown)
