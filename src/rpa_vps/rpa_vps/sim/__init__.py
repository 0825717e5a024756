"""The synthetic camera: a calibrated camera looking at a chessboard, with exact ground truth.

Make one::

    from rpa_vps.camera_model import CameraModel
    from rpa_vps.target import ChessboardTarget
    from rpa_vps.sim import SimCamera, Effects, Background, hover, approach, circle

    cam = CameraModel.from_fov(1280, 720, hfov_deg=70.0, D=(-0.25, 0.05, 0, 0, 0))
    board = ChessboardTarget(inner_cols=9, inner_rows=6, square_size_m=0.04, border_m=0.03)
    sim = SimCamera(cam, board, trajectory=hover(board, distance_m=0.8),
                    effects=Effects(noise_sigma_dn=2.0, blur_sigma_px=0.6, seed=1), supersampling=2)
    f = sim.frame(t=0.5)          # SimFrame
    f.image                       # (720, 1280, 3) uint8 bgr8
    f.T_target_in_cam             # Pose: p_cam = R @ p_target + t  (what cv2.solvePnP returns)
    f.T_cam_in_target             # the camera's pose relative to the board (the mocap truth)
    f.corners_px                  # (N, 2) exact cv2.projectPoints of board.object_points, same order
    f.corners_visible, f.in_view  # per corner / whole printed board inside the image
    sim.frame_at_pose(T)          # render any T_target_in_cam (calibration views, tests)

Conventions
    * Camera optical frame (REP-103): z forward, x right, y down; pixel centres on integers
      (OpenCV). Target frame: :mod:`rpa_vps.target` (z into the board, origin at the first inner
      corner). :mod:`rpa_vps.geometry` for ``Pose`` and the ``T_a_in_b`` naming.
    * A trajectory gives ``T_cam_in_world(t)`` (the optical frame); ``target_pose`` is
      ``T_target_in_world`` (default identity: world = target frame, as the canned trajectories
      :func:`hover`, :func:`approach`, :func:`circle` assume). ``T_target_in_cam(t) =
      T_cam_in_world(t)^-1 @ T_target_in_world``.
    * Ground truth is for scene time ``t``, the middle of the exposure when ``Effects.exposure_s``
      adds motion blur. ``frame(t)`` is a pure function of ``t`` (noise is keyed on ``t``): the
      same ``t`` gives the same image.

Rendering (:class:`Renderer`): inverse mapping of precomputed undistorted rays (one
``perspectiveTransform`` + one ``remap`` per frame), supersampling ``s`` x ``s`` per pixel then a
box filter; exact lens distortion. Effects (:class:`Effects`, all off by default): Gaussian blur,
motion blur (fixed, or from the motion over the exposure), gain / brightness, Gaussian sensor
noise (seeded), JPEG quality.

Real time (for ``camera_node`` in ``sim`` mode). The defaults (supersampling 2, no effect) make a
1280x720 frame in about 10-20 ms on one core of this machine (test/bench/bench_renderer.py), so
30 fps is sustainable; supersampling 3, exact motion blur or large blurs may not be. The node
should, at start-up::

    ok, timing = sim.realtime_capable(fps)     # measures ~10 frames now
    if ok:   # real time: at each tick, t = now - t0; frame = sim.frame(t);
             # stamp = t0 + t (the instant the scene shows); a tick whose frame is not done before
             # the next tick is dropped and counted, never published late under a wall-clock stamp.
    else:    # say so once (warning + diagnostics: timing.median_s, timing.max_fps), then run on
             # SIMULATED time: frame k has t = k / fps and stamp = t0 + k / fps, published as
             # fast as it renders (the consumer sees sim time, not wall time), or render ahead
             # into a queue if the average fits but spikes do not.

Rendering is single-threaded OpenCV/numpy; call ``cv2.setNumThreads(1)`` in the node to keep
it on one core.
"""

from rpa_vps.sim.camera import REALTIME_HEADROOM, RenderTiming, SimCamera, SimFrame
from rpa_vps.sim.effects import Effects, apply_effects, motion_kernel
from rpa_vps.sim.renderer import BACKGROUNDS, Background, Renderer
from rpa_vps.sim.trajectory import (
    FunctionTrajectory,
    StaticTrajectory,
    Trajectory,
    Waypoint,
    WaypointTrajectory,
    approach,
    as_trajectory,
    circle,
    fronto_distance_m,
    hover,
)

__all__ = [
    "BACKGROUNDS",
    "REALTIME_HEADROOM",
    "Background",
    "Effects",
    "FunctionTrajectory",
    "RenderTiming",
    "Renderer",
    "SimCamera",
    "SimFrame",
    "StaticTrajectory",
    "Trajectory",
    "Waypoint",
    "WaypointTrajectory",
    "apply_effects",
    "approach",
    "as_trajectory",
    "circle",
    "fronto_distance_m",
    "hover",
    "motion_kernel",
]
