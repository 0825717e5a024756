# Bring-up of the VPS on a Raspberry Pi companion computer (see docs/deploy.md).
#   ./rpa run rpa_vision_bringup bringup package://rpa_vision_bringup/config/pi_vps.yaml
# One process per node, as ros2 launch would start them; a node that dies is restarted.
# Images cross processes through shared memory (FASTRTPS_DEFAULT_PROFILES_FILE, set by ./rpa).
processes:
  - name: camera
    package: rpa_camera
    executable: camera_node
    params:
      source: "0"                      # /dev/video0 (a USB or CSI camera through V4L2)
      width: 1280
      height: 720
      fps: 30.0
      encoding: bgr8
      frame_id: camera_optical_frame
      camera_info_url: /etc/rpa-vision/camera_info.yaml   # from calibrate_camera
      jpeg_quality: 80                 # camera/image_raw/compressed (encoded only while recorded/viewed)
    respawn: true
  - name: vps_node
    package: rpa_vps
    executable: vps_node
    params_file: package://rpa_vps/config/vps_node.yaml
    params:                            # the pad on the ground (8x5 inner corners: no 180 deg ambiguity)
      board_inner_cols: 8
      board_inner_rows: 5
      board_square_size_m: 0.05
    respawn: true
  - name: mavlink_bridge
    package: rpa_mavlink_bridge
    executable: bridge_node
    params_file: package://rpa_mavlink_bridge/config/bridge_node.yaml   # /dev/ttyAMA0 @ 921600 (TELEM2)
    respawn: true
  - name: recorder
    package: rpa_vision_bringup
    executable: recorder
    params:
      output: /var/lib/rpa-vision/bags/flight_%Y%m%d_%H%M%S   # strftime: a new bag per start
      topics:                          # the recorder's defaults, plus the images as JPEG (~0.1-0.2 MB/frame)
        - camera/image_raw/compressed
        - camera/camera_info
        - camera/ground_truth/target_pose
        - vps/target/pose
        - vps/target/pose_cov
        - vps/vehicle/pose
        - vps/vehicle/pose_cov
        - vps/status
        - /diagnostics
    respawn: false
