# The track set a fuser broadcasts to its team on /relloc/tracks (thesis §5.3.5-5.3.6).
#
# header.stamp:    time of validity of every track in the list.
# header.frame_id: the sender's zero-roll-pitch frame, e.g. "robot3/base_stabilized".

std_msgs/Header header
uint16 sender_id                # robot id of the sending fuser (1..65535)
uint32 sequence                 # increases by one per list sent; receivers reject replays and reordering by it
Track[] tracks

# Authentication (optional team key): HMAC-SHA256 over the canonical
# serialization of (sender_id, sequence, stamp, tracks). Empty when the team
# runs without a key.
uint32 key_id                   # identifies the team key used; 0 when unsigned
uint8[] auth_tag                # 32-byte HMAC-SHA256 tag; empty when unsigned

# Compact encoding (issue 19; appended, older fields unchanged). A sender uses either
# tracks (float64, the original form) or compact_tracks (float32, covariance as
# sigmas + correlations: about 3.3x smaller); a receiver accepts both. Covered by the HMAC tag.
CompactTrack[] compact_tracks
# Delta list: 0 = a complete list; otherwise the sequence number of the complete list
# this one updates. A delta carries the navigation track and the mixtures of the robots
# whose tracks changed beyond the sender's threshold since that complete list; every
# other robot keeps its tracks of that list (the robot set is the same).
uint32 base_sequence

# Sessions (issue 20; both signed with the rest, see relloc_fuser/auth.py): a random
# nonce the sender's fuser draws at every start (and after a clock reset), and the
# sessions of the peers it heard in the last 10 s. A receiver confirms a sender's new
# session only from a list that echoes the receiver's own current session, so lists
# recorded before a restart or in an earlier run of a repeating clock are refused.
uint64 session                  # sender's session nonce; 0 = none (unsessioned sender)
uint64[] heard_sessions         # sessions of the peers heard recently (at most 256)
# Shared navigation frame (added for issue 14): the frame the navigation track
# (kind KIND_NAVIGATION) is in when the team shares it, e.g. map for robots
# self-localized in one surveyed map; empty when it is the sender's own
# odometry frame. Receivers localized in the same frame take the navigation
# frame register entry as the identity. Covered by auth_tag.
# (navigation_frame_reserved: always 0. An 8-byte field after heard_sessions: Fast CDR
# and rosbags pad an empty uint64[] differently, and a string right after it made the
# two disagree on the message size; an 8-aligned field puts both at the same offset.)
float64 navigation_frame_reserved
string navigation_frame
