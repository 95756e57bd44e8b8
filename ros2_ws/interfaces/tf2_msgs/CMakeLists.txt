cmake_minimum_required(VERSION 3.8)
project(tf2_msgs)

# ROS 2 Jazzy's tf2_msgs (ros2/geometry2, tf2_msgs 0.36): its messages, service and action, built by
# scripts/build_interfaces.sh because PyPI has no wheel of it. Left out of the upstream file: the
# ros1_bridge mapping rule and ADD_LINTER_TESTS (the build here has BUILD_TESTING off).

# Default to C++17
if(NOT CMAKE_CXX_STANDARD)
  set(CMAKE_CXX_STANDARD 17)
  set(CMAKE_CXX_STANDARD_REQUIRED ON)
endif()
if(CMAKE_COMPILER_IS_GNUCXX OR CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  add_compile_options(-Wall -Wextra -Wpedantic -Wnon-virtual-dtor -Woverloaded-virtual)
endif()

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(geometry_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/TF2Error.msg"
  "msg/TFMessage.msg"
  "srv/FrameGraph.srv"
  "action/LookupTransform.action"
  DEPENDENCIES builtin_interfaces geometry_msgs
)

ament_package()
