"""The pad as node parameters: ``target_type`` and ``charuco_*``, declared alike by every node that
renders or looks for the pad (camera_node's simulator, vps_node), so one set of values describes both."""

from __future__ import annotations

from rpa_common.params import Param

from rpa_camera.target import ARUCO_DICTIONARIES, PAD_DEFAULTS, TARGET_TYPES

TARGET_PARAMETERS: tuple[Param, ...] = (
    Param("target_type", "chessboard", "the pad: chessboard (board_*) or charuco (charuco_*: partial views, no "
          "half-turn ambiguity, to touchdown)", choices=TARGET_TYPES),
    Param("charuco_squares_x", PAD_DEFAULTS["squares_x"], "ChArUco squares per row", 3, 100),
    Param("charuco_squares_y", PAD_DEFAULTS["squares_y"], "ChArUco squares per column", 3, 100),
    Param("charuco_square_size_m", PAD_DEFAULTS["square_size_m"], "ChArUco square size (m)", 1e-4, 10.0),
    Param("charuco_marker_size_m", PAD_DEFAULTS["marker_size_m"], "ChArUco marker size (m), < the square",
          1e-4, 10.0),
    Param("charuco_dictionary", PAD_DEFAULTS["dictionary"], "ArUco dictionary of the markers (ids from 0)",
          choices=ARUCO_DICTIONARIES),
    Param("charuco_border_m", PAD_DEFAULTS["border_m"], "white margin around the squares (m)", 0.0, 10.0),
    Param("charuco_inner_squares", PAD_DEFAULTS["inner_squares"], "squares per side of the small board printed "
          "over the pad's centre (ids after the large board's; 0 = none)", 0, 100),
    Param("charuco_inner_square_size_m", PAD_DEFAULTS["inner_square_size_m"], "inner board square size (m)",
          0.0, 10.0),
    Param("charuco_inner_marker_size_m", PAD_DEFAULTS["inner_marker_size_m"], "inner board marker size (m)",
          0.0, 10.0),
)
"""Defaults: the 1.02 m nested pad of :data:`rpa_camera.target.PAD_DEFAULTS`; the values become a
target through :func:`rpa_camera.target.target_from_params`."""
