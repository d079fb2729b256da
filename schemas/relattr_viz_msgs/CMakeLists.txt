# relattr_viz_msgs: build in a ROS 2 workspace (copy or link this folder into src/, then
# colcon build --packages-select relattr_viz_msgs) to echo /place_class, /positives and
# /descriptors.
cmake_minimum_required(VERSION 3.8)
project(relattr_viz_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/FrameDescriptor.msg"
  "msg/PlaceClass.msg"
  "msg/PlacePositives.msg"
  DEPENDENCIES std_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
