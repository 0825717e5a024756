"""Camera side and vision-based positioning: image codec, camera_info, camera ingest, synthetic renderer, calibration, chessboard pose (vps_node)."""
