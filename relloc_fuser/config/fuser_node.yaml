# Defaults of relloc_fuser/fuser_node (thesis §5.4 values). Override per robot:
#   fuser_node --ros-args -r __ns:=/robot2 -p robot_id:=2 --params-file fuser_node.yaml
/**:
  ros__parameters:
    robot_id: 1                  # id l of this robot (namespace /robotN has id N)
    p_d: 0.9                     # detection probability P_D
    p_g: 0.9                     # gate probability P_G
    p_b: 0.9                     # birth probability P_B
    p_k: 0.001                   # kill probability P_K
    clutter_density: 0.001       # λ [1/m^3]
    broadcast_rate: 1.0          # [Hz] track list on /relloc/tracks
    publish_rate: 10.0           # [Hz] relloc/estimates, relloc/markers
    fusion: relay                # relay (issue 16: CI + measurement relay) | ci (eq. 5.10) | sd (eq. 5.9) | ici (inverse CI, Noack 2017)
    relay_rate: 10.0             # [Hz] increment packets on /relloc/increments (fusion relay)
    relay_window: 8.0            # [s] relay log kept for replays; older increments dropped (increment_late)
    relay_max_delay: 1.0         # [s] replay bound: increments stamped more than this before the newest
                                 #   are dropped (increment_too_late), not replayed (CPU bound; <= relay_window)
    local_update: ekf            # ekf (eq. 5.4) | iekf (thesis §4.3.2)
    heading_init_var: 0.003      # [rad^2] registration trigger (§5.3.5)
    consider_heading: true       # local fixes leave heading/velocity alone until the neighbour
                                 #   tells its own velocity (false = thesis eq. 5.4)
    ci_partial: false            # true: velocity-only lists CI-fused on the velocity rows only;
                                 #   recommended when sightings are sparse (MRCLAM: heading kept
                                 #   between sightings); false = eq. 5.10 on the whole state
    nonholonomic_var: 0.0        # [m^2/s^2] v_y = v_z = 0 prior on all neighbours (UGV-only teams)
    accel_psd: 0.01              # [m^2/s^3] neighbour acceleration noise (library default)
    turn_accel_psd: 0.01         # [rad^2/s^3] neighbour turn-rate noise
    nav_register: true           # navigation frame register (§6.2.1)
    max_list_age: 2.0            # [s]
    reorder_tolerance: 0.2       # [s]
    max_input_future: 0.1        # [s] own inputs stamped further ahead of the node clock: rejected
    max_input_age: 60.0          # [s] own inputs stamped further behind the node clock: rejected
    max_input_rate: 500.0        # [Hz] most messages/s taken from each own input topic (imu: 2x)
    max_scan_size: 64            # anonymous scans with more measurements are rejected
    # variances used when a fix reports 0 (unknown): the sensor's measured figures, the same
    # in relative_pose_node (relloc_filters/rangebearing.py says why)
    default_range_variance: 0.0001   # [m^2] sigma_r 9.7 mm (eq. 2.1) -> 10 mm
    default_azimuth_variance: 0.010247330001624878  # [rad^2] (5.8 deg)^2, ultrasonic AOA
    default_elevation_variance: 0.19038588736669287  # [rad^2] (25 deg)^2
    attitude_timeout: 1.0        # [s] older imu/data does not level fixes (unlevelled_*, WARN)
    bearing_bias_sigma: 0.0017453292519943296  # [rad] (0.1 deg) bearing error shared by own fixes
                                 #   for seconds; bounded by the relay filter like the tilt error
    seed: 0
    consistency_check: true      # quarantine peers whose lists keep failing the χ² check
    consistency_p: 0.9999        # χ² gate probability of that check
    quarantine_after: 3          # consecutive failing lists -> quarantine
    quarantine_time: 30.0        # [s] quarantine length
    release_after: 3             # consecutive agreeing lists end a quarantine early
    blame_window: 5.0            # [s] two peers failing within it: blame the local estimate
    consistency_warmup: 5.0      # [s] local tracks younger than this are not used by the check
    max_tracks: 512              # received lists with more tracks are rejected
    neighbourhood_k: 8           # track and fuse only the k nearest robots (+ keep); 0 = all-to-all
    neighbourhood_range: 0.0     # [m] only robots within this distance; 0 = any distance
    neighbourhood_keep: [0]      # robot ids always tracked and fused; [0] = none
    neighbourhood_slack: 0       # a member is dropped when it ranks beyond k + slack
    # relative height of a fix without measured elevation (ultrasonic azimuth only), as in
    # relative_pose_node: robots whose odometry pose z is their altitude above the ground (here
    # only this robot's own odom is read), robots on flat ground at ground_height; [0] = none
    altitude_ids: [0]
    ground_ids: [0]
    ground_height: 0.0           # [m]
    ground_height_variance: 0.0001  # [m^2]
    altitude_variance: 0.0001    # [m^2] of an altitude whose pose covariance is 0
    altitude_timeout: 0.5        # [s] an altitude farther than this from the fix is not used
    list_budget: 16.0            # [lists/s] peer lists fused per second, fair over senders; 0 = all
    list_encoding: float32       # float32 (CompactTrack, ~3.3x smaller) | float64 (Track)
    delta_threshold: 0.0         # [sigma] delta lists: resend a robot's tracks that moved this far; 0 = off
    full_list_every: 5           # with delta lists: a complete list every this many
    # frames ({id} = robot_id, {target} = the neighbour's id); all read-only, as in
    # relative_pose_node (see its yaml)
    base_frame: robot{id}/base_link
    stabilized_frame: robot{id}/base_stabilized
    sensor_frame: robot{id}/relloc_sensor
    sensor_mount: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]  # [m, rad] x y z roll pitch yaw (Z-Y-X) of the sensor
    neighbour_frame: robot{id}/relloc/robot{target}  # child frame on /tf (relative_pose_node: robot{id}/relloc_iekf/robot{target})
    neighbour_odom_topic: relloc/neighbours/robot{target}/odom  # nav_msgs/Odometry per neighbour
    publish_tf: false            # broadcast stabilized_frame -> neighbour_frame on /tf
    session_echo: true           # a peer's new session needs a list echoing ours (anti-replay)
    peer_rate: 10.0              # [Hz] authentic lists fused per sender at most
    max_list_rate: 200.0         # [Hz] lists taken from /relloc/tracks at most
    team_key_file: ""            # HMAC team key file: >= 64 hex digits, mode 600; "" = unsigned
    self_pose_mode: replace      # relloc/self_pose replaces the navigation track's pose (§6.2.1);
                                 #   fuse = Kalman update with it (counts it again at every sample)
    shared_frames: [map]         # self_pose frames the team shares: neighbours localized in the same
                                 #   one are fused by composing the two self-poses, refined by sightings
    await_self_pose: false       # true: lists carry no navigation track until the first self_pose,
                                 #   and no neighbour is reported from robot-to-robot tracks
                                 #   meanwhile; set it (and odom_latency) when selfloc_node runs:
                                 #   the MRCLAM evaluation's (b) runs so (relloc_sim.mrclam_eval)
    selfloc_correlation_time: 10.0  # [s] how long self-localization errors stay correlated
    shared_inflate_after: 2      # gated sightings of a pair within that time inflate its prior
    odom_latency: 0.0            # [s] odometry describes the motion this much later; set it to
                                 #   selfloc_node's odom_latency when both run (MRCLAM: 0.2)
