# Defaults of relloc_filters/relative_pose_node (thesis ch. 4). Override per robot:
#   relative_pose_node --ros-args -r __ns:=/robot2 -p robot_id:=2 --params-file relative_pose_node.yaml
/**:
  ros__parameters:
    robot_id: 1                     # id N of this robot (namespace /robotN); read-only
    filter_type: iekf               # iekf (§4.3.2) | ekf (§3.3.7) | ssiekf (§4.3.3) | se3 (App. A); read-only
    publish_rate: 10.0              # [Hz] relloc/relative_poses
    target_odom_ids: [0]            # ids M with velocities on relloc/target_odom/robot<M>; [0] = none
    track_lists_topic: /relloc/tracks  # team TrackLists: each sender's navigation-track velocity
                                    #   is its communicated velocity (not for target_odom_ids); "" = off
    # PSDs of (w_p x,y,z [m^2/s], w_theta [rad^2/s], w_v x,y,z [m^2/s^3], w_omega [rad^2/s^3])
    process_noise: [0.001, 0.001, 0.001, 0.0001, 0.02, 0.02, 0.002, 0.05]
    # variances used when a fix reports 0 (unknown): the sensor's measured figures, the same
    # in fuser_node (relloc_filters/rangebearing.py says why)
    default_range_variance: 0.0001      # [m^2] sigma_r 9.7 mm (eq. 2.1) -> 10 mm
    default_azimuth_variance: 0.010247330001624878  # [rad^2] (5.8 deg)^2, ultrasonic AOA
    default_elevation_variance: 0.19038588736669287  # [rad^2] (25 deg)^2, not observed by the array
    nonholonomic: true              # v_iy = 0 pseudo-measurement (differential-drive targets, Table 3.3)
    holonomic_target_ids: [0]       # ids M moving holonomically (MAVs): no v_iy = 0, no forward-motion
                                    #   init; heading observable only with their velocity, so list
                                    #   them in target_odom_ids too (S1/S3, Table 3.3); [0] = none
    nonholonomic_variance: 0.0001   # [m^2/s^2]
    # relative height of a fix without measured elevation (ultrasonic azimuth only, the IR
    # marker out of the image): robots whose odometry pose z is their altitude above the ground
    # (own odom, or relloc/target_odom/robot<M>; e.g. a MAV's height sensor), and robots on
    # flat ground with their body origin at ground_height; [0] = none (the fix is then
    # placed at the prediction's elevation)
    altitude_ids: [0]
    ground_ids: [0]
    ground_height: 0.0              # [m]
    ground_height_variance: 0.0001  # [m^2]
    altitude_variance: 0.0001       # [m^2] of an altitude whose pose covariance is 0
    altitude_timeout: 0.5           # [s] an altitude farther than this from the fix is not used
    initial_speed: 0.0              # [m/s] prior forward speed of a new target (0 = unknown)
    initial_speed_variance: 1.0     # [m^2/s^2]
    init_window: 1.0                # [s] heading/speed of a new target from a line fit to its first
                                    #     fixes (Lemma 3 with forward motion); 0 = thesis init (theta 0)
    init_min_speed: 0.1             # [m/s] slower targets get the thesis initialisation
    buffer_horizon: 0.5             # [s] replay window for out-of-order inputs; older ones are rejected
    lost_after: 2.0                 # [s] silence -> STATUS_LOST
    drop_after: 10.0                # [s] silence -> filter dropped
    gate_chi2: 100.0                # gross-outlier gate on the fix NIS (3 dof, 10 sigma); 0 = off
    reinit_after_gated: 5           # gated fixes in a row after which a target restarts; 0 = never
    converged_heading_std: 0.35     # [rad] below: STATUS_TRACKING (else CONVERGING)
    converged_position_std: 0.5     # [m]
    odom_timeout: 0.5               # [s] own velocity known if odom is younger
    target_velocity_timeout: 2.0    # [s]
    # ssIEKF gain parameters a0..a4 (Table 4.1, dt 0.05, multiplier 1); recompute with
    # `tune ssiekf <spec.yaml>` for other noise figures
    ssiekf_parameters: [0.135, 25.44, 0.092, 7.888, 0.114]
    ssiekf_dt: 0.05                 # [s]
    attitude_timeout: 1.0           # [s] older imu/data is not used: fixes levelled assuming level (WARN)
    check_stamps_against_clock: true  # reject stamps max_stamp_future ahead / max_stamp_age behind
                                    #   the node clock (use_sim_time with /clock, or live stamps);
                                    #   false to replay a bag without /clock
    max_stamp_future: 0.5           # [s]
    max_stamp_age: 5.0              # [s]
    reset_backwards: 2.0            # [s] stamps jumping back this far reset the tracker (bag loop)
    max_input_rate: 1000.0          # [Hz] per input topic; beyond it messages are rejected (flood)
    max_targets: 64                 # filters kept at most (a new id evicts a LOST target)
    max_pending: 64                 # initialisation windows kept at most
    max_prediction_gap: 30.0        # [s] a longer silence drops the target before predicting
    # frames ({id} = robot_id, {target} = the neighbour's id); all read-only. A fix in
    # sensor_frame is moved to base_frame with the mounting (from /tf_static when it has
    # sensor_frame -> base_frame, else sensor_mount), a fix in base_frame is levelled, one in
    # stabilized_frame is used as is; other frames are rejected (unknown_frame)
    base_frame: robot{id}/base_link
    stabilized_frame: robot{id}/base_stabilized
    sensor_frame: robot{id}/relloc_sensor
    sensor_mount: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]  # [m, rad] x y z roll pitch yaw (Z-Y-X) of the sensor
    neighbour_frame: robot{id}/relloc_iekf/robot{target}  # child frame on /tf (fuser_node: robot{id}/relloc/robot{target})
    neighbour_odom_topic: relloc/relative_poses/robot{target}/odom  # nav_msgs/Odometry per neighbour
    publish_tf: false               # broadcast stabilized_frame -> neighbour_frame on /tf
