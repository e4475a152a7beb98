# One track of a TrackList in the compact encoding (issue 19): the fields of Track with the
# covariance sent once, as standard deviations and the correlations above the diagonal, in
# float32 (36 numbers instead of 64 float64). P = D C D with D = diag(sigma), C the unit-
# diagonal correlation matrix. See relloc_fuser/core/encoding.py for the precision argument
# and the decoder's positive-definiteness guarantee.
#
# State order as Track: x, y, z [m], theta [rad], vx, vy, vz [m/s], omega [rad/s].

uint16 robot_id                 # A_r: id of the tracked robot (1..65535)
uint8 kind                      # Track.KIND_*
float32 weight                  # mixture weight w in [0, 1]
float32[8] state                # (x, y, z, theta, vx, vy, vz, omega)
float32[8] sigma                # standard deviations sqrt(P_kk) in the order of state [SI units]
float32[28] correlation         # C_jk = P_jk / (sigma_j sigma_k) for j < k, row by row: C01 C02 .. C07 C12 .. C67
bool heading_initialized        # as Track.heading_initialized
