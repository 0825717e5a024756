"""Synthetic calibration sets: board poses planned in image terms, rendered by the sim camera.

A view is given the way a person holding a board thinks of it: where the board's centre
is in the image (``u``, ``v`` as fractions of the width and height), how far away it is,
and how it is tilted (about the board's x and y axes) and rolled. :func:`view_pose`
turns that into ``T_target_in_cam``; :func:`varied_view_set` plans a set like the
thesis's best one (randomised distances and orientations over the whole frame), and
:func:`render_set` renders any list of poses into ``(name, image)`` frames with their
ground truth. The tests, the calibration benchmark and the VPS benchmark use these.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from rpa_common.geometry import Pose

from rpa_camera.camera_model import CameraModel
from rpa_camera.errors import CalibrationError
from rpa_sim.render import SimCamera, SimFrame
from rpa_sim.render.trajectory import fronto_distance_m


def _rot(axis: str, deg: float) -> np.ndarray:
    a = math.radians(deg)
    c, s = math.cos(a), math.sin(a)
    if axis == "x":
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == "y":
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def view_pose(sim: SimCamera, u: float, v: float, distance_m: float, tilt_x_deg: float = 0.0,
              tilt_y_deg: float = 0.0, roll_deg: float = 0.0) -> Pose:
    """``T_target_in_cam`` with the board centre on the pixel (u * width, v * height),
    ``distance_m`` from the camera, tilted ``tilt_x_deg`` about the board's x axis and
    ``tilt_y_deg`` about its y axis, then rolled ``roll_deg`` in the image plane.
    No tilt = fronto-parallel (board plane parallel to the image plane)."""
    cam = sim.camera
    ray = cam.undistort_points(np.array([[u * (cam.width - 1), v * (cam.height - 1)]]))[0]
    d = np.array([ray[0], ray[1], 1.0])
    centre_cam = distance_m * d / np.linalg.norm(d)
    R = _rot("z", roll_deg) @ _rot("y", tilt_y_deg) @ _rot("x", tilt_x_deg)
    return Pose(R, centre_cam - R @ sim.target.center)


def tilt_deg(pose: Pose) -> float:
    """Angle between the board normal and the optical axis."""
    return math.degrees(math.acos(min(1.0, abs(float(pose.R[2, 2])))))


def fits(sim: SimCamera, pose: Pose, margin_squares: float = 0.5, margin_px: float = 2.0) -> bool:
    """Whether a detector can see the whole pattern: every inner corner, and the squares
    plus ``margin_squares`` of the white border around them, at least ``margin_px`` inside
    the image."""
    _, vis = sim.project(pose, sim.target.object_points)
    if not np.all(vis):
        return False
    x0, x1, y0, y1 = sim.target.squares_extent_m
    m = margin_squares * sim.target.square_size_m
    x0, x1, y0, y1 = x0 - m, x1 + m, y0 - m, y1 + m
    s = np.linspace(0.0, 1.0, 12, endpoint=False)
    edge = np.concatenate([np.column_stack([x0 + (x1 - x0) * s, np.full_like(s, y0)]),
                           np.column_stack([np.full_like(s, x1), y0 + (y1 - y0) * s]),
                           np.column_stack([x1 - (x1 - x0) * s, np.full_like(s, y1)]),
                           np.column_stack([np.full_like(s, x0), y1 - (y1 - y0) * s])])
    px, ok = sim.project(pose, np.column_stack([edge, np.zeros(len(edge))]))
    cam = sim.camera
    inside = ((px[:, 0] >= margin_px) & (px[:, 0] <= cam.width - 1 - margin_px)
              & (px[:, 1] >= margin_px) & (px[:, 1] <= cam.height - 1 - margin_px))
    return bool(np.all(ok & inside))


def varied_view_set(sim: SimCamera, n: int = 20, seed: int = 0, near_fill: float = 0.8, far_fill: float = 0.3,
                    max_tilt_deg: float = 40.0) -> list[Pose]:
    """``n`` views in the spirit of the thesis's best set: distances from where the board
    spans ``near_fill`` of the image width to where it spans ``far_fill``, board centres
    spread over the frame (the four corners first), and random tilts of up to
    ``max_tilt_deg`` about random axes. Every view shows the whole board."""
    if n < 1:
        raise CalibrationError(f"a view set needs n >= 1, got {n}")
    rng = np.random.default_rng(seed)
    hfov = sim.camera.hfov_deg
    d_near = fronto_distance_m(sim.target, hfov, near_fill)
    d_far = fronto_distance_m(sim.target, hfov, far_fill)
    # (u, v, distance fraction 0 = near .. 1 = far, max roll, tilt scale): the image corners
    # first, from far and from mid range with the board nearly square to the frame so that
    # it reaches into them, then the edges and the centre; then random views.
    corners = [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)]
    anchors = ([(u, v, 1.0, 3.0, 0.5) for u, v in corners] + [(0.5, 0.5, 0.0, 20.0, 1.0)]
               + [(u, v, 0.55, 3.0, 0.5) for u, v in corners]
               + [(u, v, 0.4, 20.0, 1.0) for u, v in ((0.5, 0.0), (1.0, 0.5), (0.5, 1.0), (0.0, 0.5))]
               + [(0.5, 0.5, 1.0, 20.0, 1.0)]
               + [(u, v, 0.8, 10.0, 1.0) for u, v in corners])
    poses: list[Pose] = []
    for i in range(n):
        if i < len(anchors):
            u, v, frac, max_roll, tilt_scale = anchors[i]
        else:
            u, v = rng.uniform(0.0, 1.0, 2)
            frac, max_roll, tilt_scale = rng.uniform(), 20.0, 1.0
        dist = d_near * (d_far / d_near) ** frac
        tilt = tilt_scale * max_tilt_deg * math.sqrt(rng.uniform(0.15, 1.0))
        axis = rng.uniform(0.0, 2 * math.pi)
        tx, ty = tilt * math.cos(axis), tilt * math.sin(axis)
        roll = rng.uniform(-max_roll, max_roll)
        poses.append(fit_in_view(sim, float(u), float(v), dist, tx, ty, roll))
    return poses


def _largest(ok, lo: float = 0.0, hi: float = 1.0) -> float:
    """The largest k in [lo, hi] with ok(k), by bisection (ok(lo) is assumed)."""
    if ok(hi):
        return hi
    for _ in range(8):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


def fit_in_view(sim: SimCamera, u: float, v: float, dist: float, tx: float, ty: float, roll: float) -> Pose:
    """The pose nearest (u, v) that shows the whole pattern: pulled towards the image
    centre along the diagonal, then pushed back out along each axis as far as it fits
    (so a board aimed at a corner ends up in it); moved farther away if it never fits."""
    for _ in range(12):
        def pose_at(a: float, b: float, d: float = dist) -> Pose:
            return view_pose(sim, 0.5 + a * (u - 0.5), 0.5 + b * (v - 0.5), d, tx, ty, roll)

        if fits(sim, pose_at(0.0, 0.0)):
            s = _largest(lambda k, p=pose_at: fits(sim, p(k, k)))
            a = _largest(lambda k, p=pose_at, s=s: fits(sim, p(k, s)), s, 1.0)
            b = _largest(lambda k, p=pose_at, a=a: fits(sim, p(a, k)), s, 1.0)
            return pose_at(a, b)
        dist *= 1.15
    raise CalibrationError("cannot fit the board in view (is it larger than the field of view?)")


def render_set(sim: SimCamera, poses: Sequence[Pose], prefix: str = "view") -> list[tuple[str, np.ndarray, SimFrame]]:
    """Render ``poses``: ``(name, bgr image, SimFrame with the ground truth)`` for each."""
    out = []
    for i, pose in enumerate(poses):
        f = sim.frame_at_pose(pose, t=float(i))
        out.append((f"{prefix}{i:03d}", f.image, f))
    return out


def model_residual_px(estimated: CameraModel, truth: CameraModel, step_px: int = 16,
                      depth_m: float = 1.0) -> np.ndarray:
    """How well ``estimated`` reproduces ``truth`` across the whole frame, in pixels.

    A plane at ``depth_m`` that fills the frame is seen by the true camera on a grid of
    pixels every ``step_px``; its pose is solved with the estimated model from those
    pixels (as a positioning system would), and the points are re-projected through the
    estimated model. Returns the (N,) distances to the true pixels. A focal length or
    principal point slightly off is absorbed by the pose; a wrong distortion is not.
    """
    import cv2

    u, v = np.meshgrid(np.arange(0, truth.width, step_px, dtype=np.float64),
                       np.arange(0, truth.height, step_px, dtype=np.float64))
    u[:, -1], v[-1, :] = truth.width - 1, truth.height - 1
    pix = np.stack([u.ravel(), v.ravel()], axis=1)
    rays = truth.undistort_points(pix)
    pts = np.hstack([rays * depth_m, np.full((len(rays), 1), depth_m)])
    r0, t0 = np.zeros((3, 1)), np.zeros((3, 1))  # the truth's pose: refine from it, never a far-off solution
    if estimated.is_fisheye:
        norm = cv2.fisheye.undistortPoints(pix.reshape(-1, 1, 2), estimated.K, estimated.D.reshape(4, 1))
        ok, r, t = cv2.solvePnP(pts, norm.reshape(-1, 2), np.eye(3), None, r0, t0, useExtrinsicGuess=True)
    else:
        ok, r, t = cv2.solvePnP(pts, pix, estimated.K, estimated.dist_coeffs, r0, t0, useExtrinsicGuess=True)
    if not ok:
        raise CalibrationError("cannot solve the comparison pose")
    R, _ = cv2.Rodrigues(r)
    proj = estimated.project(pts @ R.T + t.reshape(1, 3))
    return np.linalg.norm(proj - pix, axis=1)
