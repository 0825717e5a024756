"""Camera side and vision-based positioning.

Image codec, camera_info, camera ingest, synthetic renderer, calibration, chessboard pose (vps_node).
"""
