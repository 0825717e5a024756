# The autopilot as rpa_mavlink_bridge sees it: its latest HEARTBEAT and the link state.
# Published on every autopilot heartbeat and whenever the link state changes.
std_msgs/Header header          # stamp = when the bridge received it (bridge clock)
string link_state               # "opening", "waiting", "connected", "lost" or "closed"
bool connected                  # an autopilot heartbeat arrived within autopilot_timeout_s
string url                      # the link, e.g. "serial:/dev/ttyAMA0@921600"
uint8 system_id                 # MAVLink system id of the autopilot (0 when none seen)
uint8 component_id              # its component id (1 = MAV_COMP_ID_AUTOPILOT1)
uint8 vehicle_type              # MAV_TYPE (2 = quadrotor)
uint8 autopilot_type            # MAV_AUTOPILOT (3 = ArduPilot)
string mode                     # flight mode name, e.g. "LOITER", "GUIDED_NOGPS" ("Mode(N)" if unknown)
uint32 custom_mode              # the raw custom_mode number
bool armed
uint8 system_status             # MAV_STATE (3 = standby, 4 = active)
string system_status_name       # "STANDBY", "ACTIVE", ...
float32 heartbeat_age_s         # since the last autopilot heartbeat (NaN when none seen)
