# bridge_node on a Raspberry Pi wired to a Pixhawk's TELEM2 (see the package README).
# Start: ./rpa run rpa_mavlink_bridge bridge_node --ros-args --params-file <this file>
# Values not listed keep their defaults (bridge_node --help lists them all).
/**/mavlink_bridge:           # any namespace (a bare "mavlink_bridge:" key applies only to /mavlink_bridge)
  ros__parameters:
    input_type: pose_cov              # vps/vehicle/pose_cov, PoseWithCovarianceStamped
    status_topic: vps/status          # reset_counter source
    status_wait_s: 0.1                # a pose waits at most this long for the status of its frame
    url: /dev/ttyAMA0                 # Pi GPIO14/15 (PL011, with dtoverlay=disable-bt)
    baud: 921600                      # = ArduPilot SERIAL2_BAUD 921
    system_id: 1                      # the vehicle's own system id
    component_id: 197                 # MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY
    heartbeat_rate_hz: 1.0
    autopilot_timeout_s: 3.0
    reconnect_period_s: 1.0           # first wait before re-opening after a link error, then doubling
    reconnect_max_period_s: 5.0       # up to this
    signing_key_file: ""              # e.g. /etc/rpa-vision/mavlink.key from mavlink_keygen (mode 600); "" = unsigned
    pose_publisher_node: vps_node     # poses only while this node is the pose topic's one publisher (README: Security)
    rate_cap_hz: 30.0                 # ArduPilot needs >= 4 Hz and fuses at most one every 20 ms
    pose_timeout_s: 0.3               # ArduPilot calls the sensor unhealthy after 300 ms
    max_future_stamp_s: 1.0           # a VpsStatus stamped further ahead of the node clock is dropped
    expected_frame_id: map
    covariance_source: message        # falls back to the noise below when a message has none
    position_noise_m: 0.05
    roll_pitch_noise_deg: 2.0
    yaw_noise_deg: 3.0
    send_speed: false
    set_origin: false                 # true (with the origin below) when flying without GNSS
    origin_latitude_deg: 0.0
    origin_longitude_deg: 0.0
    origin_altitude_m: 0.0            # AMSL
    local_position_rate_hz: 5.0
    ekf_status_rate_hz: 2.0
    attitude_rate_hz: 50.0            # ATTITUDE_QUATERNION -> autopilot/imu (vps_node attitude_aiding); 0 = off
    attitude_stddev_deg: 0.5          # autopilot/imu orientation covariance (1 sigma, each axis)
    gyro_stddev_dps: 0.5
    timesync_period_s: 1.0            # TIMESYNC maps the autopilot's boot time onto ROS time
    attitude_link_delay_s: 0.003      # assumed until TIMESYNC answers
    landing_target: false             # true for precision landing (PLND_TYPE 1; README: Precision landing)
    landing_target_max_age_s: 0.2
    landing_target_id: 0
    landing_target_aim_m: [0.0, 0.0, 0.0]   # [0, 0, 0]: the pad's centre, from vps_node's /tf_static; else a point
                                            # in the target frame (m)
    landing_target_board_frame_id: board    # as vps_node's board_frame_id / target_frame_id
    landing_target_frame_id: target
    landing_target_size_m: [0.0, 0.0]       # printed pad size (m), for size_x / size_y; 0 = not sent
    landing_target_position: true     # position form (BODY_FRD): then PLND_ORIENT 25, PLND_YAW_ALIGN 0
    camera_rpy_deg: [180.0, 0.0, -90.0]     # as vps_node's: downward camera, image top forward
