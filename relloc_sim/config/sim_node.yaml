# Defaults of every sim_node parameter (relloc_sim/relloc_sim/sim_node.py).
/**:
  ros__parameters:
    scenario: demo_3robots        # ready-made name (config/scenarios/<name>.yaml) or a YAML path
    seed: 0                       # same seed, same output
    rate_factor: 1.0              # sim s per wall s; 0 = as fast as possible
    duration: 0.0                 # [s] sim time to run; 0 = the scenario's duration
    stamp_offset: 0.0             # [s] added to sim time in stamps and on /clock
    publish_clock: true           # /clock (rosgraph_msgs/Clock) for use_sim_time consumers
    publish_relative_truth: true  # /truth/robotN/relative_poses
    publish_range_bearing: true   # false: sensor_nodes fed by the node emulator measure instead
    exit_when_done: true          # shut down linger_s after the last event
    linger_s: 1.0                 # [s] wall time to stay up after the last event
    start_delay_s: 0.0            # [s] wall time to wait before sim time starts
    start_wall_time: 0.0          # [s] system-clock epoch of sim time 0 shared by several instances; 0 = off
    # robots: unset = every robot of the scenario (a list of ids publishes only those)
