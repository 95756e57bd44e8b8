# The simulator's default ring (sonar_fusion_common.ring.make_ring()): 8 sonars at 45 deg on a 0.25 m radius.
# Beam geometry (fov, min/max range) comes from each Range message. Test: test_sensor_ring.py.
robot_radius: 0.25
sensors:
- {frame_id: sonar_0_link, x: 0.25, y: 0.0, yaw: 0.0}
- {frame_id: sonar_1_link, x: 0.1767766952966369, y: 0.17677669529663687, yaw: 0.7853981633974483}
- {frame_id: sonar_2_link, x: 1.5308084989341915e-17, y: 0.25, yaw: 1.5707963267948966}
- {frame_id: sonar_3_link, x: -0.17677669529663687, y: 0.1767766952966369, yaw: 2.356194490192345}
- {frame_id: sonar_4_link, x: -0.25, y: 3.061616997868383e-17, yaw: 3.141592653589793}
- {frame_id: sonar_5_link, x: -0.17677669529663692, y: -0.17677669529663687, yaw: 3.9269908169872414}
- {frame_id: sonar_6_link, x: -4.592425496802574e-17, y: -0.25, yaw: 4.71238898038469}
- {frame_id: sonar_7_link, x: 0.17677669529663684, y: -0.17677669529663692, yaw: 5.497787143782138}
lasers:                               # the simulator's scanner (sonar_sim_node laser: true)
- {frame_id: laser_link, x: 0.1, y: 0.0, yaw: 0.0}
