"""Calibration on synthetic renders with known intrinsics and distortion.

The renderer (rpa_sim.render) casts every pixel's exact ray through the true lens, so the
truth is known exactly: the recovered fx, fy must be within 0.5 %, cx, cy within 2 px, and
the recovered model must reproduce the true one to under 0.2 px across the whole frame
(corners included), measured with :func:`model_residual_px`.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from rpa_camera.calibration.detect import DetectorConfig, find_corners
from rpa_camera.calibration.pipeline import run
from rpa_camera.calibration.report import undistort_image
from rpa_camera.calibration.solve import CalibrationConfig, calibrate
from rpa_camera.camera_model import CameraModel
from rpa_camera.target import ChessboardTarget
from rpa_sim.calibration_views import model_residual_px, render_set, tilt_deg, varied_view_set, view_pose
from rpa_sim.render import Effects, SimCamera

BOARD = ChessboardTarget(9, 6, 0.03)
# a cheap wide lens, as on the thesis's drone camera (k1 about -0.25), at 640x480
TRUTH = CameraModel.from_fov(640, 480, 70.0, D=(-0.25, 0.07, 0.001, -0.0008, -0.01), cx=322.5, cy=236.0)
EFFECTS = Effects(noise_sigma_dn=1.5, blur_sigma_px=0.5, seed=3)


@pytest.fixture(scope="module")
def sim() -> SimCamera:
    return SimCamera(TRUTH, BOARD, effects=EFFECTS)


@pytest.fixture(scope="module")
def frames(sim):
    return render_set(sim, varied_view_set(sim, 24, seed=1))


@pytest.fixture(scope="module")
def classic(frames):
    return run([(n, im) for n, im, _ in frames], BOARD)


def assert_intrinsics_close(cam: CameraModel, truth: CameraModel, f_tol: float = 0.005, c_tol: float = 2.0):
    assert abs(cam.fx / truth.fx - 1) < f_tol, (cam.fx, truth.fx)
    assert abs(cam.fy / truth.fy - 1) < f_tol, (cam.fy, truth.fy)
    assert abs(cam.cx - truth.cx) < c_tol, (cam.cx, truth.cx)
    assert abs(cam.cy - truth.cy) < c_tol, (cam.cy, truth.cy)


def test_view_pose_puts_the_board_where_asked(sim):
    pose = view_pose(sim, 0.25, 0.7, 0.6, tilt_x_deg=30.0, tilt_y_deg=-20.0, roll_deg=10.0)
    centre_cam = pose.apply(BOARD.center.reshape(1, 3))[0]
    px, _ = cv2.projectPoints(centre_cam.reshape(1, 3), np.zeros(3), np.zeros(3), TRUTH.K, TRUTH.D)
    np.testing.assert_allclose(px.reshape(2), [0.25 * 639, 0.7 * 479], atol=1e-6)
    assert np.linalg.norm(centre_cam) == pytest.approx(0.6)
    # tilt of a rotation about x by 30 then y by -20: cos(tilt) = cos 30 cos 20
    expected = math.degrees(math.acos(math.cos(math.radians(30)) * math.cos(math.radians(20))))
    assert tilt_deg(pose) == pytest.approx(expected)


def test_detected_corners_match_the_ground_truth(frames, classic):
    errs = []
    for (name, _img, f), (vname, det) in zip(frames, classic.collector.views, strict=False):
        assert name == vname
        truth = f.corners_px
        if np.linalg.norm(det.corners[0] - truth[0]) > np.linalg.norm(det.corners[0] - truth[-1]):
            truth = truth[::-1]
        errs.append(np.linalg.norm(det.corners - truth, axis=1))
    errs = np.concatenate(errs)
    assert np.median(errs) < 0.1 and errs.max() < 0.5


def test_recovers_the_true_camera_across_the_frame(classic):
    r = classic.result
    assert len(r.used_views) >= 22  # the planner keeps every board fully in view
    assert r.rms_px < 0.2
    assert_intrinsics_close(r.camera, TRUTH)
    resid = model_residual_px(r.camera, TRUTH, step_px=8)  # every 8th pixel, the four corner pixels included
    assert resid.max() < 0.2, f"max {resid.max():.3f} px, p99 {np.percentile(resid, 99):.3f} px"
    assert r.intrinsics_std["fx"] < 0.002 * r.camera.fx


def test_a_good_set_draws_no_warning(classic):
    assert classic.warnings == [], [str(w) for w in classic.warnings]


def test_the_residual_measure_sees_a_wrong_distortion():
    """model_residual_px must not forgive a distortion error (it is the yardstick above)."""
    wrong = CameraModel(TRUTH.width, TRUTH.height, TRUTH.K, TRUTH.D + np.array([0.01, 0, 0, 0, 0]))
    assert model_residual_px(TRUTH, TRUTH).max() < 1e-3
    assert model_residual_px(wrong, TRUTH).max() > 1.0
    shifted = TRUTH.K.copy()
    shifted[0, 2] += 1.0  # a principal point 1 px off is absorbed by the pose, mostly
    assert model_residual_px(CameraModel(640, 480, shifted, TRUTH.D), TRUTH).max() < 0.3


def test_sb_detector_recovers_the_camera(frames):
    sub = [(n, im) for n, im, _ in frames[:14]]
    r = run(sub, BOARD, DetectorConfig("sb")).result
    assert len(r.used_views) >= 12
    assert r.rms_px < 0.3
    assert_intrinsics_close(r.camera, TRUTH)


def test_fisheye_model_recovers_an_equidistant_lens():
    truth = CameraModel(640, 480, [[330.0, 0, 321.0], [0, 330.0, 238.5], [0, 0, 1]], D=(0.02, -0.01, 0.003, -0.001),
                        distortion_model="equidistant")  # about 88 deg HFOV
    sim = SimCamera(truth, BOARD, effects=EFFECTS)
    # the first 14 planned views (the later, strongly tilted corner views are too curved
    # for the classic detector at this field of view)
    frames = render_set(sim, varied_view_set(sim, 14, seed=1))
    fe = run([(n, im) for n, im, _ in frames], BOARD, config=CalibrationConfig(model="fisheye"))
    cam = fe.result.camera
    assert cam.distortion_model == "equidistant"
    assert fe.result.rms_px < 0.2
    assert_intrinsics_close(cam, truth)
    resid = model_residual_px(cam, truth, step_px=8)
    # the extreme corners look out at about 60 deg, beyond every board: bound them looser
    assert np.percentile(resid, 99) < 0.2 and resid.max() < 0.6
    pin = run([(n, im) for n, im, _ in frames], BOARD).result
    assert pin.rms_px > 3 * fe.result.rms_px  # plumb_bob cannot follow this lens


def test_an_outlier_view_is_rejected_and_the_rest_unchanged(classic):
    views = list(classic.collector.views[:16])
    clean = calibrate(views, BOARD)
    name, det = views[5]
    rng = np.random.default_rng(7)
    bad = type(det)(det.corners + rng.normal(0.0, 2.0, det.corners.shape), det.pattern_size, det.image_size)
    r = calibrate([*views[:5], (name, bad), *views[6:]], BOARD)
    assert [v.name for v in r.rejected_views] == [name]
    assert r.rejected_views[0].error_px > 1.5
    without = calibrate(views[:5] + views[6:], BOARD).camera
    np.testing.assert_allclose(r.camera.K, without.K, rtol=1e-9)
    assert clean.rms_px == pytest.approx(r.rms_px, rel=0.2)
    kept = calibrate([*views[:5], (name, bad), *views[6:]], BOARD, CalibrationConfig(reject_outliers=False))
    assert kept.rms_px > 2 * r.rms_px and not kept.rejected_views


def test_rejection_never_takes_more_than_a_quarter_of_the_views(classic):
    views = list(classic.collector.views[:8])
    rng = np.random.default_rng(1)
    noisy = [(n, type(d)(d.corners + rng.normal(0, 0.5 + 2.0 * i, d.corners.shape), d.pattern_size, d.image_size))
             for i, (n, d) in enumerate(views)]
    r = calibrate(noisy, BOARD)
    assert len(r.rejected_views) <= 2


def test_projection_matrix_alpha_zero_keeps_only_valid_pixels(classic):
    white = np.full((480, 640), 255, np.uint8)
    r0 = classic.result
    und0 = undistort_image(r0, white)
    assert np.mean(und0[2:-2, 2:-2] == 0) < 0.001  # alpha 0: no black border inside
    r1 = calibrate(classic.collector.views, BOARD, CalibrationConfig(alpha=1.0))
    und1 = undistort_image(r1, white)
    assert np.mean(und1 == 0) > 0.02  # alpha 1: the whole source image, so black corners
    assert r1.camera.P[0, 0] < r0.camera.P[0, 0]
    np.testing.assert_allclose(r1.camera.K, r0.camera.K)


def test_find_corners_refuses_a_board_near_the_image_edge(sim):
    img = sim.frame_at_pose(view_pose(sim, 0.5, 0.5, 0.5)).image
    det = find_corners(img, BOARD, DetectorConfig(border_px=0.0))
    assert det is not None
    margin = min(det.corners[:, 0].min(), det.corners[:, 1].min(), 639 - det.corners[:, 0].max(),
                 479 - det.corners[:, 1].max())
    assert find_corners(img, BOARD, DetectorConfig(border_px=margin - 2.0)) is not None
    assert find_corners(img, BOARD, DetectorConfig(border_px=margin + 2.0)) is None


def test_fast_check_misses_small_boards_the_detector_finds(sim):
    """Why the fast check is off by default for folders: it rejects boards whose squares
    are under about 12-14 px, which the full detector still finds (documented limit)."""
    from rpa_sim.render.trajectory import fronto_distance_m

    small = sim.frame_at_pose(view_pose(sim, 0.5, 0.5, fronto_distance_m(BOARD, 70.0, 0.15), 20.0, 10.0)).image
    det = find_corners(small, BOARD)
    assert det is not None and det.subpix_half_window <= 4  # squares of about 9 px
    assert find_corners(small, BOARD, DetectorConfig(fast_check=True)) is None
    large = sim.frame_at_pose(view_pose(sim, 0.5, 0.5, fronto_distance_m(BOARD, 70.0, 0.4), 20.0, 10.0)).image
    assert find_corners(large, BOARD, DetectorConfig(fast_check=True)) is not None
