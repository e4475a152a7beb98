# Information increments of fusion = relay (issue 16, relloc_fuser/core/relay.py) on
# /relloc/increments: the sender's own measurements since its last packet or list,
# and those of other robots it relays to peers that do not hear them. Receivers fuse
# every (origin, sequence) once, whatever path it came over.
#
# header.stamp: the sender's fuser time; header.frame_id: its zero-roll-pitch frame.

std_msgs/Header header
uint16 sender_id                # robot id of the sending fuser
uint16[] origin                 # per increment: the robot that measured it
uint32[] sequence               # per increment: increases by one per increment of its origin
float64[] stamp                 # per increment: time of validity [s]
uint8[] kind                    # per increment: 0 odometry, 1 identified sighting
uint16[] target                 # per increment: sighted robot (kind 1), 0 (kind 0)
# Concatenated values, 8 per odometry increment (v_x, v_y, v_z [m/s] body, omega
# [rad/s], noise PSD of the four [m^2/s, rad^2/s]) and 9 per sighting (z in the
# origin's zero-roll-pitch frame [m] (3), upper triangle of R row-major [m^2] (6)).
float32[] values
uint16[] peers                  # senders whose lists the sender fused in the last 3 s
# Authentication (optional team key, as TrackList): HMAC-SHA256 over the canonical
# bytes of every field above (relloc_fuser/msg_conv.py); empty when unsigned.
uint32 key_id
uint8[] auth_tag
