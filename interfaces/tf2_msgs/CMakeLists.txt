# tf2_msgs (TFMessage only) for environments whose ROS comes from the PyPI wheels (they have no tf2_msgs).
# Built by interfaces/build.sh with the rosidl generators from PyPI; a robot PC with ROS 2 Jazzy from apt
# already has the real tf2_msgs and needs none of this.
cmake_minimum_required(VERSION 3.16)
project(tf2_msgs)
find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(geometry_msgs REQUIRED)
rosidl_generate_interfaces(${PROJECT_NAME} "msg/TFMessage.msg" DEPENDENCIES geometry_msgs)
ament_export_dependencies(rosidl_default_runtime)
ament_package()
