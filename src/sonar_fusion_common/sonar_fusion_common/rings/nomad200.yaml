# Nomad 200: 16 Polaroid sonars, sonar i at yaw i * 22.5 deg on a 0.225 m radius (Player's nomad driver).
robot_radius: 0.25
sensors:
- {frame_id: sonar_0, x: 0.225, y: 0.0, yaw: 0.0}
- {frame_id: sonar_1, x: 0.207873, y: 0.086104, yaw: 0.392699}
- {frame_id: sonar_2, x: 0.159099, y: 0.159099, yaw: 0.785398}
- {frame_id: sonar_3, x: 0.086104, y: 0.207873, yaw: 1.178097}
- {frame_id: sonar_4, x: 0.0, y: 0.225, yaw: 1.570796}
- {frame_id: sonar_5, x: -0.086104, y: 0.207873, yaw: 1.963495}
- {frame_id: sonar_6, x: -0.159099, y: 0.159099, yaw: 2.356194}
- {frame_id: sonar_7, x: -0.207873, y: 0.086104, yaw: 2.748894}
- {frame_id: sonar_8, x: -0.225, y: 0.0, yaw: 3.141593}
- {frame_id: sonar_9, x: -0.207873, y: -0.086104, yaw: 3.534292}
- {frame_id: sonar_10, x: -0.159099, y: -0.159099, yaw: 3.926991}
- {frame_id: sonar_11, x: -0.086104, y: -0.207873, yaw: 4.31969}
- {frame_id: sonar_12, x: -0.0, y: -0.225, yaw: 4.712389}
- {frame_id: sonar_13, x: 0.086104, y: -0.207873, yaw: 5.105088}
- {frame_id: sonar_14, x: 0.159099, y: -0.159099, yaw: 5.497787}
- {frame_id: sonar_15, x: 0.207873, y: -0.086104, yaw: 5.890486}
