"""Vision-based positioning: chessboard detector, pose solver, tracking and ``vps_node``.

The camera side (codec, camera model, camera_node, calibration, renderer) is in ``rpa_camera``.
"""
