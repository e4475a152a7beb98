cmake_minimum_required(VERSION 3.16)
project(relloc_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/RangeBearing.msg"
  "msg/RangeBearingArray.msg"
  "msg/RawSensorFrame.msg"
  "msg/RelativePose.msg"
  "msg/RelativePoseArray.msg"
  "msg/Track.msg"
  "msg/CompactTrack.msg"
  "msg/TrackList.msg"
  "msg/RelayIncrements.msg"
  DEPENDENCIES std_msgs geometry_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
