# Per-frame status of vps_node (one message per processed image).
std_msgs/Header header          # stamp = the image's capture stamp
bool detected                   # target found and pose accepted this frame
string track_state              # "acquired" or "lost"
uint8 reset_counter             # increments when the track restarts discontinuously (wraps at 256, as MAVLink's)
float32 reprojection_error_px   # RMS reprojection error of the accepted pose (NaN when not detected)
float32 latency_ms              # from image receipt (callback) to publication, in vps_node
string detector_path            # "roi", "guided", "downscaled" or "" (how the board was found; see rpa_vps docs/vps.md)
string rejected_reason          # why a detection was rejected by a gate ("" when accepted)
string attitude_aiding          # the accepted pose: "aided" (roll/pitch constrained by autopilot/imu), "off", or why not: "missing", "stale", "inconsistent" ("" when not detected)
