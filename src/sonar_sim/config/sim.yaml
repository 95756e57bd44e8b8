# Parameters of sonar_sim_node (ros2 run sonar_sim sonar_sim_node --ros-args --params-file <this>)
/**:
  ros__parameters:
    world: lab                    # lab | hospital | path to a map_server YAML
    num_points: 4500              # sensing instants (the paper: 4500 random points)
    seed: 1
    mode: random_points           # random_points | wander | teleop (cmd_vel)
    rate: 100.0                   # sensing instants per second
    echo_model: cone              # cone (a real sonar, the mapper's defaults) | axis (the paper's echoes)
    range_noise_std: 0.05         # m
    bearing_noise_std_deg: 2.0    # deg
    num_sonars: 8
    laser: false                  # true: also a laser scanner on scan (sensor_msgs/LaserScan, laser_link)
    laser_mount: [0.1, 0.0, 0.0]  # x, y (m), yaw (rad) of laser_link in the base frame
    laser_range_noise_std: 0.01   # m
    reliable: true
    wait_for_subscribers: 1       # start once every topic has this many subscribers (0: at once)
