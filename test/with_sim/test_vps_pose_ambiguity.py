"""The planar two-fold ambiguity: a small board at range, seen close to fronto-parallel.

A planar target's pose has two minima of the reprojection error (the tilt and its mirror
about the line of sight). When the board is small in the image they fit about equally well,
so a solver that always takes IPPE's best solution flips between them frame to frame (as
apriltag_ros is reported to do). The track's rotation must keep the choice consistent, and
the covariance must cover the mode that was not taken.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from rpa_common.geometry import Pose
from rpa_common.rotations import rotation_angle, so3_exp

from rpa_camera.camera_model import CameraModel
from rpa_camera.target import ChessboardTarget
from rpa_sim.render import Effects, SimCamera
from rpa_vps.vps import FrameChain, VpsPipeline, nees, pose_error, pose_from_xyz_rpy_deg, solve_pose

BOARD = ChessboardTarget(7, 5, 0.028)
CAMERA = CameraModel.from_fov(800, 450, 70.0, D=(-0.2, 0.04, 0.0, 0.0, 0.0))
TILT_DEG = 10.0


def tilted(k: int = 0, distance_m: float = 2.5) -> Pose:
    tilt = math.radians(TILT_DEG + 2.0 * math.sin(0.4 * k))
    R = so3_exp([tilt, 0.3 * tilt, 0.05 + 0.01 * math.sin(0.3 * k)])
    return Pose(R, np.array([0.03, -0.02, distance_m + 0.05 * math.sin(0.2 * k)]) - R @ BOARD.center)


def test_without_a_prior_the_mirror_solution_wins_often_with_the_track_almost_never():
    truth = tilted()
    clean = CAMERA.project(truth.apply(BOARD.object_points))  # squares of 6.4 px
    rng = np.random.default_rng(1)
    wrong_free = wrong_tracked = 0
    nees_free, nees_tracked = [], []
    n = 300
    for _ in range(n):
        img = clean + rng.normal(0.0, 0.25, clean.shape)
        free = solve_pose(BOARD.object_points, img, CAMERA)
        tracked = solve_pose(BOARD.object_points, img, CAMERA, prior_R=truth.R)
        # the mirror mode lies about twice the tilt away from the truth
        wrong_free += math.degrees(rotation_angle(free.R, truth.R)) > TILT_DEG
        wrong_tracked += math.degrees(rotation_angle(tracked.R, truth.R)) > TILT_DEG
        nees_free.append(nees(pose_error(free.R, free.t, truth.R, truth.t), free.cov))
        nees_tracked.append(nees(pose_error(tracked.R, tracked.t, truth.R, truth.t), tracked.cov))
    assert wrong_free >= 0.1 * n, wrong_free
    assert wrong_tracked <= 0.02 * n, wrong_tracked
    # the covariance stays honest in both cases: the mixture term covers the other mode
    assert 3.0 <= np.mean(nees_free) <= 12.0
    assert 3.0 <= np.mean(nees_tracked) <= 12.0


def test_ambiguous_fit_inflates_the_rotation_covariance():
    truth = tilted()
    img = CAMERA.project(truth.apply(BOARD.object_points)) + np.random.default_rng(2).normal(0, 0.25, (35, 2))
    est = solve_pose(BOARD.object_points, img, CAMERA)
    assert est.ambiguous and est.alternative_rms_px < 1.5 * est.rms_px
    rot_sd_deg = np.degrees(np.sqrt(np.diag(est.cov)[3:5]))
    assert rot_sd_deg.max() > 2.0  # a few degrees, as the two modes are ~20 deg apart


@pytest.mark.parametrize("seed", [5])
def test_rendered_sequence_keeps_one_mode(seed):
    # Noisy enough that the image cannot always tell the two modes apart (at noise 4, blur 0.8, JPEG 70 the
    # detector's corners, 0.10 px RMS here, decided every frame; these give 7-12 ambiguous of 20 over seeds 5-7).
    sim = SimCamera(CAMERA, BOARD, effects=Effects(noise_sigma_dn=5.0, blur_sigma_px=1.0, jpeg_quality=60, seed=seed),
                    supersampling=2)
    pipe = VpsPipeline(BOARD, FrameChain(BOARD, pose_from_xyz_rpy_deg((0, 0, 0), (180, 0, -90))))
    detected = ambiguous = contender = 0
    for k in range(20):
        truth = tilted(k)
        gray = cv2.cvtColor(sim.frame_at_pose(truth, t=k / 30).image, cv2.COLOR_BGR2GRAY)
        r = pipe.process(gray, CAMERA, k / 30)
        if not r.detected:
            continue
        detected += 1
        ambiguous += r.estimate.ambiguous
        contender += r.estimate.alternative_rms_px < 1.5 * r.estimate.rms_px
        assert math.degrees(rotation_angle(r.target_in_cam.R, truth.R)) < TILT_DEG, k
    assert detected >= 16
    # the case is really ambiguous: the mirror mode fits within 1.5x the RMS error in most
    # frames, and within the noise (so the track decided) in some
    assert contender >= detected // 2 and ambiguous >= 3
