"""Issue 21 item 3: the corner noise behind the covariance comes from the recent frames, not one frame alone.

One frame's 35 residuals sometimes fit far below the true noise (0.02-0.05 px against a typical 0.15 px
beyond ~1.75 m face-on, with no smaller error), and its covariance was then ~25x too small.
"""

from __future__ import annotations

import math

import numpy as np
from rpa_common.geometry import Pose
from rpa_common.rotations import so3_exp

from rpa_camera.camera_model import CameraModel
from rpa_camera.target import ChessboardTarget
from rpa_vps.vps import nees, pose_error
from rpa_vps.vps.pose import CovarianceModel, NoiseHistory, reprojection_jacobian, solve_pose

CAMERA = CameraModel.from_fov(1280, 720, 70.0)
BOARD = ChessboardTarget(7, 5, 0.028)


def _sigma(r: np.ndarray) -> float:
    return math.sqrt(float(r @ r) / (r.size - 6))


def test_the_floor_is_the_median_of_the_last_window_frames():
    h = NoiseHistory(3)
    assert h.floor_px() == 0.0
    rng = np.random.default_rng(0)
    res = [rng.normal(0, s, 70) for s in (0.1, 0.3, 0.2, 0.05)]
    for r in res:
        h.add(r)
    assert h.floor_px() == np.median([_sigma(r) for r in res[1:]])  # the oldest fell out of the window
    base = CovarianceModel(sigma_floor_px=0.02)
    assert h.model(base).sigma_floor_px == h.floor_px()
    assert h.model(CovarianceModel(sigma_floor_px=5.0)).sigma_floor_px == 5.0  # it only raises the floor
    off = NoiseHistory(0)
    off.add(res[0])
    assert off.floor_px() == 0.0 and off.model(base) is base


def test_frames_that_fit_too_well_keep_an_honest_covariance():
    """Every frame's pose is as wrong as 0.15 px of corner noise makes it (the error drawn from that
    covariance: an error common to the corners, which their residuals cannot show), but on every third
    frame the independent corner noise is only 0.02 px: those frames' own residuals say 0.02 px."""
    truth = Pose(so3_exp([0.05, -0.04, 0.3]), np.array([0.05, -0.02, 2.5]) - BOARD.center)
    _, J, _ = reprojection_jacobian(BOARD.object_points, truth.R, truth.t, CAMERA)
    cov_true = 0.15 ** 2 * np.linalg.inv(J.T @ J)
    nees6 = {}
    for w in (0, 30):
        hist = NoiseHistory(w)
        rng = np.random.default_rng(4)
        out = []
        for k in range(150):
            d = rng.multivariate_normal(np.zeros(6), cov_true)
            seen = Pose(so3_exp(d[3:]) @ truth.R, truth.t + d[:3])  # the pose the corners say
            iid = 0.02 if k % 3 == 0 else 0.15
            px = CAMERA.project(seen.apply(BOARD.object_points)) + rng.normal(0, iid, (BOARD.n_corners, 2))
            est = solve_pose(BOARD.object_points, px, CAMERA, cov_model=hist.model(CovarianceModel()))
            out.append(nees(pose_error(est.R, est.t, truth.R, truth.t), est.cov) / 6)
            hist.add(est.residuals_px)
        nees6[w] = np.array(out)
    alone, running = nees6[0], nees6[30]
    low = np.arange(150) % 3 == 0
    # the frame's residuals alone: the well-fitting frames are over-confident ...
    assert np.median(alone[low]) > 5.0 * np.median(alone[~low])
    assert np.mean(alone[low] > 10) > 0.2
    # ... the running estimate makes them like the others: NEES/6 about 1, hardly any frame above 10
    assert np.median(running[low]) < 1.5 * np.median(running[~low])
    assert 0.5 < np.mean(running) < 2.0
    assert np.mean(running > 10) <= 0.02
