# Defaults of every parameter of sensor_node (relloc_sensor_driver).
# Use:  sensor_node --ros-args --params-file config/sensor_node.yaml
/**:
  ros__parameters:
    port: /dev/ttyUSB0              # coordinator radio (XBee transparent mode) or pyserial URL
    baud: 115200
    xbee_mode: transparent          # transparent (ATAP 0) | api (ATAP 1) | api_escaped (ATAP 2)
    max_xbee_sources: 64            # API mode: source radios with own parser (LRU, flood bound)
    node_ids: [1, 2, 3]             # robot ids of the sensor nodes; Mesh transmit order
    configuration: star             # star | mesh  (thesis §2.3.4)
    star_transmitter: 0             # Star's fixed transmitter; 0 = first of node_ids
    slot_period: 0.1                # [s] T; Star cycle T, Mesh cycle nT
    late_tolerance: 0.01            # [s] a sync later than this is counted late
    calibration_default: ""         # "" = share/relloc_sensor_driver/config/calibration_default.yaml
    calibration_files: [""]         # per node, "id=path", e.g. ["2=/calib/node2.yaml"]
    frame_id_format: "robot{id}/relloc_sensor"
    range_bearing_topic_format: relloc/range_bearing   # with {id}: one topic per observer
    reconnect_min_backoff: 0.1      # [s]
    reconnect_max_backoff: 2.0      # [s]
    diagnostics_period: 1.0         # [s]
    node_timeout: 3.0               # [s] node not heard -> stale in diagnostics
