# EKF_STATUS_REPORT of the autopilot, relayed by rpa_mavlink_bridge.
std_msgs/Header header          # stamp = when the bridge received it (bridge clock)
uint16 flags                    # EKF_STATUS_FLAGS bitmask
string[] flags_set              # names of the set bits, e.g. ["EKF_ATTITUDE", "EKF_POS_HORIZ_REL"]
float32 velocity_variance       # ArduPilot reports these as test ratios (< 1 passes, > 1 is rejected)
float32 pos_horiz_variance
float32 pos_vert_variance
float32 compass_variance
float32 terrain_alt_variance
float32 airspeed_variance
