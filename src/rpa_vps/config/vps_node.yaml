# Example parameters of vps_node (ros2 run rpa_vps vps_node --ros-args --params-file vps_node.yaml).
# Every value here is the default unless said otherwise; see src/rpa_vps/docs/vps.md.
/**/vps_node:                 # any namespace (a bare "vps_node:" key applies only to /vps_node)
  ros__parameters:
    # The chessboard: inner corners and square size (the thesis board: 7 x 5, 28 mm).
    # Prefer a board with board_inner_cols + board_inner_rows odd (e.g. 8 x 5): its colouring is not
    # symmetric under a half turn, so its yaw is never ambiguous by 180 deg.
    board_inner_cols: 7
    board_inner_rows: 5
    board_square_size_m: 0.028

    # The pad: chessboard (the board_* above) or charuco (a ChArUco pad: partial views, no half-turn
    # ambiguity, to touchdown). The charuco_* defaults are the 1.02 m nested pad: 8 x 8 squares of
    # 12 cm with a 6 x 6 board of 3 cm squares over its centre (inner_squares 0: none).
    target_type: chessboard
    charuco_squares_x: 8
    charuco_squares_y: 8
    charuco_square_size_m: 0.12
    charuco_marker_size_m: 0.09
    charuco_dictionary: DICT_4X4_100
    charuco_border_m: 0.03
    charuco_inner_squares: 6
    charuco_inner_square_size_m: 0.03
    charuco_inner_marker_size_m: 0.0225

    # Camera optical frame in base_link (FLU): position (m) and roll, pitch, yaw about the
    # fixed x, y, z axes (deg). 180, 0, -90: looking straight down, image top = vehicle front.
    # -90, 0, -90: looking forward along base_link x, image up = vehicle up.
    camera_xyz_m: [0.0, 0.0, 0.0]
    camera_rpy_deg: [180.0, 0.0, -90.0]

    # The board frame (origin at the centre of the inner corners, x along the columns, z out of
    # the printed face) in map. 0,0,0: lying face up, columns pointing along map x (east).
    # A board on a wall facing map -y: board_rpy_deg: [90.0, 0.0, 0.0].
    board_xyz_m: [0.0, 0.0, 0.0]
    board_rpy_deg: [0.0, 0.0, 0.0]
    map_frame_id: map
    # The target pose's frame when an image arrives without a frame_id, and the camera's frame on
    # /tf_static: set it to the camera's frame_id (camera_node's default is the same).
    camera_frame_id: camera_optical_frame

    # TF (docs/vps.md, "TF"). /tf_static, latched: base_link -> camera_frame_id, map -> board ->
    # target (and map -> odom, identity, when tf_vehicle_parent is odom). /tf: map (or odom) ->
    # base_link for each pose, stamped with the image.
    base_frame_id: base_link
    odom_frame_id: odom
    board_frame_id: board
    target_frame_id: target
    publish_tf_static: true
    publish_tf: true               # live
    tf_vehicle_parent: map         # map | odom (REP-105; odom coincides with map)
    # ArduPilot's DDS interface (AP_DDS): external odometry as odom -> base_link on /ap/tf
    # (fixed frame names, best effort, keep last 5), an alternative to the MAVLink bridge.
    publish_ap_tf: false

    # Outlier gates and the track.
    gate_max_reprojection_px: 2.0
    gate_max_jump_m: 0.15
    gate_max_speed_mps: 5.0
    gate_max_jump_deg: 20.0
    gate_max_rate_dps: 360.0
    gate_reinit_after: 5
    track_timeout_s: 0.5

    # Covariance model (checked for consistency in test/bench/bench_vps.py and bench_vps_aiding.py).
    cov_sigma_floor_px: 0.02
    cov_noise_window: 30            # floor: the median corner noise of the last 30 frames (0 = this frame's)
    cov_inflation: 1.0
    # The calibration's own 1-sigma of fx fy cx cy: calibrate_camera's OUT_report.json (camera.std) for the
    # camera_info in use. Empty: the fallback cov_focal_sigma_rel / cov_principal_sigma_px below (0 and 0 for
    # an exact model, e.g. the sim's true camera).
    calibration_report: ""
    cov_focal_sigma_rel: 0.001
    cov_principal_sigma_px: 0.1

    # Attitude aiding: roll/pitch from autopilot/imu (bridge_node) constrain the pose (test/bench/bench_vps_aiding.py).
    attitude_aiding: true
    attitude_topic: autopilot/imu
    attitude_max_age_s: 0.05        # an attitude further than this from the image's stamp is stale
    attitude_default_sigma_deg: 1.0 # when the Imu's orientation covariance is all zero (unknown)
    attitude_tilt_sigma_deg: 0.2    # board levelness + camera mounting, added to the attitude's
    attitude_gate_chi2: 13.8        # refuse an attitude the image disagrees with (2 dof, 99.9 %)

    # Detector cost controls.
    detector_search_width_px: 640
    detector_budget_px: 300000     # work budget of a frame: pixels searched in all (not time: any CPU alike)
    detector_max_window_px: 40000  # the most pixels the chessboard detector is given in one window

    # What to publish.
    publish_target: true
    publish_vehicle: true
    publish_covariance: true
