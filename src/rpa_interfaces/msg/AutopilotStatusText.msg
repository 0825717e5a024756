# STATUSTEXT from the autopilot (multi-chunk texts joined), relayed by rpa_mavlink_bridge.
std_msgs/Header header          # stamp = when the bridge received it (bridge clock)
uint8 severity                  # MAV_SEVERITY: 0 emergency ... 4 warning, 6 info, 7 debug
string severity_name            # "EMERGENCY", "WARNING", "INFO", ...
string text
