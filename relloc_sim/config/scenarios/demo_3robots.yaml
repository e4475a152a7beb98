# Default demo: two UGVs and one MAV for ~60 s, moving enough that every
# relative state is observable (target motion with constrained transverse
# velocity, thesis §3.4.2 / Table 3.3), identified range/bearing over a
# 3-node TDMA Mesh (thesis §2.3.4), IMU/magnetometer/odometry on every robot.
name: demo_3robots
description: 2 UGVs (circle, figure-eight) and 1 MAV (waypoint loop with altitude changes), TDMA Mesh
reference: "relloc demo; sensor figures of thesis §2.3 and §5.4"
duration: 60.0
tdma:
  mode: mesh
  slot: 0.1            # T [s] (thesis §2.3.4: T = 100 ms); cycle nT = 0.3 s
sensor_defaults:
  range_bearing:
    sigma_range: 0.01      # [m]   thesis §5.4
    sigma_azimuth: 0.002   # [rad] thesis §5.4
    sigma_elevation: 0.002 # [rad]
    p_detect: 0.9          # thesis §5.4
    clutter_rate: 0.02     # false detections per slot
    range_max: 12.0
  imu: {rate: 100.0}
  mag: {rate: 50.0}
  # altimeter_sigma: the MAV's height sensor (thesis §2.3.2: ultrasonic height measurement
  # of the aerial robots; 1 cm is our figure): its odom pose z is its altitude above the
  # ground, which relative_pose_node and fuser_node use to place fixes without a measured
  # elevation (the IR marker out of the camera's image: ultrasonic azimuth only)
  odom: {rate: 20.0, sigma_v: 0.01, sigma_omega: 0.001, altimeter_sigma: 0.01}
  truth: {rate: 50.0}
robots:
  - id: 1
    type: ugv
    trajectory: {type: circle, center: [0.0, 0.0], radius: 2.0, speed: 0.4}
  - id: 2
    type: ugv
    trajectory: {type: figure_eight, center: [1.0, 4.0], size_x: 3.0, size_y: 2.0, period: 30.0}
  - id: 3
    type: mav
    trajectory:
      type: waypoints
      points: [[-3.0, -2.0], [3.0, -3.0], [4.0, 3.0], [-1.0, 5.0], [-4.0, 2.0]]
      speed: 0.8
      altitude: {z0: 1.5, amplitude: 0.5, period: 20.0}
      yaw_mode: rate
      yaw_rate: 0.15
