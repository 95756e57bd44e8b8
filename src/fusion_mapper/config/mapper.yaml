# Parameters of fusion_mapper_node. Defaults for a real sonar ring; see README "Hook up your robot".
/**:
  ros__parameters:
    fusion_rule: bayes            # fuzzy_max | fuzzy_dombi | bayes | dempster_shafer (settable at run time)
    dombi_lambda: 4.0             # (0, 64], settable at run time
    range_topics: [sonar/range_0, sonar/range_1, sonar/range_2, sonar/range_3,
                   sonar/range_4, sonar/range_5, sonar/range_6, sonar/range_7]
    scan_topics: ['']             # sensor_msgs/LaserScan topics, e.g. [scan] ('' entries are ignored)
    odom_topic: odom
    pose_source: odometry         # odometry | pose (geometry_msgs/PoseWithCovarianceStamped) | tf | fixed
    fixed_pose: [0.0, 0.0, 0.0]   # pose_source fixed: x, y, yaw of a stationary rig
    sensor_ring: sim_ring8        # sim_ring8 | pioneer_p3dx | nomad200 | path to a ring YAML
    sensor_qos: auto              # auto: as each topic's publishers offer; best_effort matches every driver; reliable (KEEP_ALL) loses nothing
    map_extent: auto              # auto: grows wherever readings reach; fixed: the grid below, clipped
    max_cells: 16000000           # the largest map auto grows to
    width: 200                    # cells (with auto: the start)
    height: 150
    resolution: 0.1               # m
    origin_x: 0.0
    origin_y: 0.0
    publish_rate: 2.0             # Hz
    foxglove_port: 0              # the live view to Foxglove on ws://127.0.0.1:<port> (foxglove-sdk); 0 = off
    k_e: 0.3
    k_o: 0.9
    delta_r: 0.25
    occupancy_profile: cusp
    visibility_range: 0.0         # 0: no far-range attenuation
    clear_on_max_reading: true    # +inf (no echo) clears the cone; off for the simulator's axis echoes
    fov_scale: 1.0                # the model's cone / the sensor's field of view; 0.3 for the axis echoes
    neighbour_safe: true
    clear_footprint: true         # the cells under the robot at each pose are free
    footprint_radius: 0.0         # m; 0: the ring's robot_radius
    use_tf: true                  # mounts from /tf_static and /tf first, the ring YAML as fallback
    base_frame: base_link
    tf_map_frame: odom            # pose_source tf: poses tf_map_frame -> base_frame
    laser_k_e: 0.6                # the laser's inverse model
    laser_k_o: 0.9
    laser_delta_r: 0.1            # m
    laser_beam_width: 0.0         # rad; 0: a ray (each beam's cells, each scan's once); > 0: a cone that wide
    laser_max_range: 30.0         # m: laser beams cut here (an echo beyond clears to it); 0: the scan's range_max
    beam_stride: 1                # fuse every n-th beam of a scan
    pose_timeout: 5.0             # s a reading waits for a pose at or after its stamp
    max_kept_readings: 2000000    # readings kept to re-fuse on a rule change
    checkpoint_period: 0.0        # s between checkpoints into save_dir (0: none)
    resume: false                 # reload save_dir/<map_name>.checkpoint.npz at start
    save_dir: maps
    map_name: map
