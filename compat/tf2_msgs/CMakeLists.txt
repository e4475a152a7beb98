cmake_minimum_required(VERSION 3.16)
project(tf2_msgs)

# Interface-identical stand-in for ros2/geometry2's tf2_msgs (TFMessage only), built by
# scripts/setup.sh only when the ROS installation has no tf2_msgs (see compat/README.md).
find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(geometry_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/TFMessage.msg"
  DEPENDENCIES geometry_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
