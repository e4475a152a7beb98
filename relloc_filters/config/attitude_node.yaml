# Defaults of relloc_filters/attitude_node (RINCF, thesis §4.3.5). All read-only: the
# gains are computed once at start-up from the noise figures below. Override per robot:
#   attitude_node --ros-args -r __ns:=/robot2 --params-file attitude_node.yaml
# Noise figures (densities: the gains follow sample_rate; for another IMU rate the
# correction is scaled by dt/dt_nom): chosen by leave-one-group-out cross-validation over
# the 21 shared BROAD trials (python -m relloc_filters.cv_attitude,
# bench/results/attitude_cv.md), gyro noise measured on BROAD trial 01's rest phase. This
# file is the setting the benchmarks report as "node default"; the code defaults of
# attitude_node equal it (test_attitude_fast).
/**:
  ros__parameters:
    filter_type: rincf              # rincf (§4.3.5) | ncf (Mahony, §4.3.4) | ekf (MEKF)
    use_mag: true                   # fuse imu/mag (9D); false = 6D (heading on gyro only)
    mag_timeout: 0.1                # [s] max stamp difference IMU - magnetometer sample
    sample_rate: 100.0              # [Hz] nominal IMU rate the gains are designed for
    gyro_noise_density: 0.00012     # [rad/s/sqrt(Hz)]
    gyro_bias_random_walk: 0.000005 # [rad/s^2/sqrt(Hz)] = rad/s/sqrt(s)
    acc_noise_density: 0.006        # [m/s^2/sqrt(Hz)]  effective (sensor + platform motion)
    mag_noise_density: 0.05         # [uT/sqrt(Hz)]     effective
    mag_field_norm: 50.0            # [uT] |b_e| used to express the mag noise as an angle
    mag_dip_deg: 60.0               # [deg] dip for the first design; re-measured at start
    rincf_selective: true           # §4.4.4: mag corrects heading only, acc roll/pitch only
    rincf_high_rate: false          # p1/p2 terms (§4.3.5); hurt on BROAD, see bench results
    rincf_acc_heading_compensation: true  # keep acc columns of heading rows (see Rincf)
    rincf_extensions: robust        # none (thesis form) | robust (3 s low-pass, mag norm/dip
                                    #   gates 15 %/8 deg, ZARU; service.NODE_* presets)
    odom_compensation: full         # off | centripetal (w x v) | full (w x v + dv/dt): remove the
                                    #   platform acceleration seen on `odom` from the accelerometer
    odom_timeout: 0.25              # [s] older odometry is not used (uncompensated, WARN)
    initial_gyro_bias_std: 0.008726646259971648  # [rad/s] (0.5 deg/s) gyro bias std at start:
                                    #   the initial covariance of the published orientation
    check_stamps_against_clock: true  # reject stamps max_stamp_future ahead / max_stamp_age behind
                                    #   the node clock (use_sim_time with /clock, or live stamps);
                                    #   false to replay a bag without /clock
    max_stamp_future: 0.5           # [s]
    max_stamp_age: 5.0              # [s]
    reset_backwards: 2.0            # [s] stamps jumping back this far reset the filter (bag loop)
    max_input_rate: 2000.0          # [Hz] per input topic; beyond it messages are rejected (flood)
    robot_id: 1                     # id N of this robot: {id} in the frame names below
    base_frame: robot{id}/base_link # body frame = IMU frame (parent of the /tf transform)
    stabilized_frame: robot{id}/base_stabilized  # zero-roll-pitch frame (thesis §3.3.4)
    publish_tf: false               # /tf base_frame -> stabilized_frame once per estimate
    input_poll_period: 0.02         # [s] inputs taken (by a thread) and filtered together this
                                    #   often: adds at most this much delay to imu/data, the
                                    #   estimates are the same. 20 ms: a 1 kHz IMU costs 6.8-9.2 %
                                    #   of a core on the loaded 2-core machine (10 ms: 12.0 %, 40 ms:
                                    #   7.2 %; bench/results/attitude_node_load_interleaved.md);
                                    #   0 = one executor wake-up per message, ~4x the CPU
