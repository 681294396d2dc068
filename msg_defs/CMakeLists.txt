cmake_minimum_required(VERSION 3.8)
project(hasel_ssm_interfaces)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/ControllerState.msg"
  "msg/Excitation.msg"
  "msg/FeedbackState.msg"
  "msg/FeedforwardState.msg"
  "msg/JointReference.msg"
  "msg/MuscleCommand.msg"
  "msg/PlantFault.msg"
  DEPENDENCIES builtin_interfaces std_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
