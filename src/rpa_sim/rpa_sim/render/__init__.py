"""The synthetic camera: a calibrated camera looking at a chessboard, with exact ground truth.

Make one::

    from rpa_camera.camera_model import CameraModel
    from rpa_camera.target import ChessboardTarget
    from rpa_sim.render import SimCamera, Effects, Background, hover, approach, circle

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

Non-smooth input (5 fps views that jump, dropped frames, a gust, a board that returns after 1 s
out of view): :mod:`rpa_sim.render.nonsmooth`.

Conventions
    * Camera optical frame (REP-103): z forward, x right, y down; pixel centres on integers
      (OpenCV). Target frame: :mod:`rpa_camera.target` (z into the board, origin at the first inner
      corner). :mod:`rpa_common.geometry` for ``Pose`` and the ``T_a_in_b`` naming.
    * A trajectory gives ``T_cam_in_world(t)`` (the optical frame); ``target_pose`` is
      ``T_target_in_world`` (default identity: world = target frame, as the canned trajectories
      :func:`hover`, :func:`approach`, :func:`circle` assume). ``T_target_in_cam(t) =
      T_cam_in_world(t)^-1 @ T_target_in_world``.
    * Ground truth is for scene time ``t``, the middle of the exposure when ``Effects.exposure_s``
      adds motion blur. ``frame(t)`` is a pure function of ``t`` (noise is keyed on ``t``): the
      same ``t`` gives the same image.

Rendering (:class:`Renderer`, see :mod:`rpa_sim.render.renderer`): inverse mapping of
precomputed undistorted rays (exact lens distortion: one ``perspectiveTransform`` + one
``remap`` per frame, only over the rows/columns that can see the board); ``supersampling`` s:
s x s samples per pixel on a rotated grid, then a box filter; the board texture is a pyramid
sampled bilinearly at the level whose texel spans at most ``texel_px`` output pixels (default
``2 / s``). Together they keep rendered edges and corners free of pixel locking: corners
detected with findChessboardCorners + cornerSubPix land within ~0.07 px (median) of the ground
truth at ss=2, with or without distortion. Construction precomputes the rays (~2.4 s for
1280x720 at ss=2, 3.7 M samples, ~0.4 s at ss=1): build a SimCamera once. Effects
(:class:`Effects`, all off by default): Gaussian blur, motion blur (fixed, or from the motion
over the exposure: a kernel, or the exact mean of several renders), gain / brightness,
Gaussian sensor noise (seeded), JPEG quality.

Real time (``camera_node`` in ``sim`` mode; numbers: test/bench/bench_renderer.py, one core of
this shared machine). At 1280x720, ss=2 (the default), no effect: ~8-9 ms per frame hovering
with the board over half the image width, so 30 fps is sustainable on one core with room for
blur, noise and JPEG (~18 ms together). The cost grows with the image area the board covers:
a board filling the whole frame costs ~30 ms at ss=2 (~5 ms at ss=1, ~80 ms at ss=3); exact
motion blur costs ``motion_samples`` renders. So the node should, at start-up::

    ok, timing = sim.realtime_capable(fps)     # renders ~10 frames of ITS trajectory now
    if ok:   # real time: at each tick, t = now - t0; frame = sim.frame(t);
             # stamp = t0 + t (the instant the scene shows); a tick whose frame is not done before
             # the next tick is dropped and counted, never published late under a wall-clock stamp.
    else:    # say so once (warning + diagnostics: timing.median_s, timing.max_fps), then run on
             # SIMULATED time: frame k has t = k / fps and stamp = t0 + k / fps, published as
             # fast as it renders (the consumer sees sim time, not wall time), or render ahead
             # into a queue if the average fits but spikes do not.

Rendering is single-threaded OpenCV/numpy (call ``cv2.setNumThreads(1)`` in the node to keep it
on one core); only the one-off ray precompute uses a thread per available core.
"""

from rpa_sim.render import nonsmooth
from rpa_sim.render.camera import REALTIME_HEADROOM, RenderTiming, SimCamera, SimFrame
from rpa_sim.render.effects import Effects, apply_effects, motion_kernel
from rpa_sim.render.renderer import BACKGROUNDS, Background, Renderer
from rpa_sim.render.trajectory import (
    FunctionTrajectory,
    StaticTrajectory,
    Trajectory,
    Waypoint,
    WaypointTrajectory,
    approach,
    as_trajectory,
    circle,
    fast,
    fronto_distance_m,
    hover,
    landing,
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
    "fast",
    "fronto_distance_m",
    "hover",
    "landing",
    "motion_kernel",
    "nonsmooth",
]
