# Pioneer 3-DX front (0-7) and rear (8-15) sonar rings: ARIA p3dx parameters (mm, deg) in metres and
# radians, x forward, y left. RosAria names them in one PointCloud; per-sensor frames here are sonar_<i>.
# Pioneer sonars range to about 5 m.
robot_radius: 0.26
sensors:
- {frame_id: sonar_0, x: 0.069, y: 0.136, yaw: 1.570796, max_range: 5.0}
- {frame_id: sonar_1, x: 0.114, y: 0.119, yaw: 0.872665, max_range: 5.0}
- {frame_id: sonar_2, x: 0.148, y: 0.078, yaw: 0.523599, max_range: 5.0}
- {frame_id: sonar_3, x: 0.166, y: 0.027, yaw: 0.174533, max_range: 5.0}
- {frame_id: sonar_4, x: 0.166, y: -0.027, yaw: -0.174533, max_range: 5.0}
- {frame_id: sonar_5, x: 0.148, y: -0.078, yaw: -0.523599, max_range: 5.0}
- {frame_id: sonar_6, x: 0.114, y: -0.119, yaw: -0.872665, max_range: 5.0}
- {frame_id: sonar_7, x: 0.069, y: -0.136, yaw: -1.570796, max_range: 5.0}
- {frame_id: sonar_8, x: -0.157, y: -0.136, yaw: -1.570796, max_range: 5.0}
- {frame_id: sonar_9, x: -0.203, y: -0.119, yaw: -2.268928, max_range: 5.0}
- {frame_id: sonar_10, x: -0.237, y: -0.078, yaw: -2.617994, max_range: 5.0}
- {frame_id: sonar_11, x: -0.255, y: -0.027, yaw: -2.96706, max_range: 5.0}
- {frame_id: sonar_12, x: -0.255, y: 0.027, yaw: 2.96706, max_range: 5.0}
- {frame_id: sonar_13, x: -0.237, y: 0.078, yaw: 2.617994, max_range: 5.0}
- {frame_id: sonar_14, x: -0.203, y: 0.119, yaw: 2.268928, max_range: 5.0}
- {frame_id: sonar_15, x: -0.157, y: 0.136, yaw: 1.570796, max_range: 5.0}
