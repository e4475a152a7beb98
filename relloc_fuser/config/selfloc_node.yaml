# Defaults of relloc_fuser/selfloc_node (landmark self-localization, thesis §6.2.1).
# Noise figures: calibrated on UTIAS MRCLAM dataset 6 by
#   python -m relloc_sim.mrclam_eval <dataset> --out ...   ("calibration" in the JSON)
# (odometry latency and motion-dependent noise PSD over 5 s windows; the camera's range bias over
# the bearing (8-10 % short at the edge of the image); range/bearing residual models
# with their AR(1) inflation and the inflation for errors shared by the landmarks of one camera
# frame). Re-calibrate for other robots/cameras.
# Known map: give landmark_ids/x/y/std in a params file of your own, e.g.
#   landmark_ids: [6, 7, 8]
#   landmark_x: [1.0, 2.0, 3.0]
#   landmark_y: [0.5, -1.0, 2.0]
#   landmark_std: [0.001]          # one value for all, or one per landmark
# and run: selfloc_node --ros-args -r __ns:=/robot2 -p robot_id:=2 \
#            --params-file selfloc_node.yaml --params-file my_map.yaml
# landmark_ids [0] (the default) selects EKF SLAM in robotN/odom.
/**:
  ros__parameters:
    robot_id: 1
    landmark_ids: [0]
    landmark_x: [0.0]
    landmark_y: [0.0]
    landmark_std: [0.0]
    map_frame: map
    q_v: 0.000001           # [m^2/s] odometry forward-velocity noise PSD at rest
    q_omega: 0.00024        # [rad^2/s] odometry yaw-rate noise PSD at rest
    q_v_per_m: 0.0064       # [m^2/m] PSD growth with |v|: q_v + q_v_per_m |v|
    q_omega_per_rad: 0.0071 # [rad^2/rad] PSD growth with |omega| (turns: 4x the PSD at 0.4 rad/s)
    sigma_range: 0.00053    # [m] sigma_0 of sigma_r^2 = sigma_0^2 + (k r)^2 (AR(1)- and frame-inflated)
    range_sigma_per_m: 0.078 # [m/m] k (of the bias-corrected range)
    sigma_bearing: 0.031    # [rad] (AR(1)- and frame-inflated)
    range_bias: [0.034, -0.0034, -0.46] # camera: r_meas = r (1 + c0 + c1 a + c2 a^2), a the bearing [rad]
    gate_probability: 0.999 # chi^2_2 gate against misread identities
    odom_latency: 0.2       # [s] commanded velocity -> motion delay
    scale_prior_std: 0.2    # prior sigma of the odometry scale errors
    publish_rate: 20.0      # [Hz] relloc/self_pose
    max_input_rate: 500.0   # [Hz] most messages per second taken from each input topic
    max_input_future: 0.1   # [s] inputs stamped further ahead of the node clock: rejected
    max_input_age: 60.0     # [s] inputs stamped further behind the node clock: rejected
    seed: 0
