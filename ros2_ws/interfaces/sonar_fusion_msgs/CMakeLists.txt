cmake_minimum_required(VERSION 3.8)
project(sonar_fusion_msgs)

# The sonar-fusion suite's own interfaces: the evidence a robot's mapper publishes for a fleet's
# merger (msg/EvidenceTiles) and the service that asks a mapper for all of it (srv/GetEvidence).
# Built by scripts/build_interfaces.sh here (no binary package of it exists), or by colcon on a
# ROS 2 install.

if(NOT CMAKE_CXX_STANDARD)
  set(CMAKE_CXX_STANDARD 17)
  set(CMAKE_CXX_STANDARD_REQUIRED ON)
endif()
if(CMAKE_COMPILER_IS_GNUCXX OR CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  add_compile_options(-Wall -Wextra -Wpedantic)
endif()

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/EvidenceTiles.msg"
  "srv/GetEvidence.srv"
  DEPENDENCIES std_msgs
)

ament_package()
