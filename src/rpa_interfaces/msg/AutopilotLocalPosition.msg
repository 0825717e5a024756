# LOCAL_POSITION_NED of the autopilot converted to ENU (REP-103), so it compares directly
# with the VPS pose it is fed: the autopilot's local frame is the EKF origin's NED frame,
# which is the VPS map frame when EK3_SRC1_POSXY = 6 (ExternalNav) and EK3_SRC1_YAW = 6.
std_msgs/Header header          # frame_id = the bridge's autopilot_frame_id ("map"); stamp = receipt time
uint32 time_boot_ms             # the autopilot's own timestamp
geometry_msgs/Point position_m  # ENU, metres
geometry_msgs/Vector3 velocity_mps  # ENU, metres per second
