"""Calibration on real photos: OpenCV's own 13 left-camera views (640x480, 9x6 inner
corners, 25 mm squares) against OpenCV's published result beside them
(``left_intrinsics.yml``: fx = fy = 535.92, cx 342.28, cy 235.57, RMS 0.39 px, left02
the outlier view). Skips when ../shared is absent."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from rpa_camera.calibration.coverage import SampleSelector, view_params
from rpa_camera.calibration.detect import DetectorConfig, find_corners, guess_pattern_size
from rpa_camera.calibration.pipeline import ViewCollector, finish
from rpa_camera.calibration.solve import CalibrationConfig, calibrate
from rpa_camera.calibration.sources import read_gray
from rpa_camera.target import ChessboardTarget

REPO = Path(__file__).resolve().parents[3]
DATA = REPO.parent / "shared" / "data" / "opencv_calib" / "samples_data"
FILES = sorted(DATA.glob("left*.jpg"))
pytestmark = pytest.mark.skipif(len(FILES) != 13 or not (DATA / "left_intrinsics.yml").is_file(),
                                reason=f"OpenCV sample views not found in {DATA} (../shared absent)")
BOARD = ChessboardTarget(9, 6, 0.025)


@pytest.fixture(scope="module")
def reference() -> dict:
    fs = cv2.FileStorage(str(DATA / "left_intrinsics.yml"), cv2.FILE_STORAGE_READ)
    K = fs.getNode("camera_matrix").mat()
    ref = {"fx": K[0, 0], "fy": K[1, 1], "cx": K[0, 2], "cy": K[1, 2],
           "rms": fs.getNode("avg_reprojection_error").real(),
           "per_view": fs.getNode("per_view_reprojection_errors").mat().ravel(),
           "D": fs.getNode("distortion_coefficients").mat().ravel()}
    fs.release()
    return ref


@pytest.fixture(scope="module")
def images() -> dict[str, np.ndarray]:
    return {f.name: read_gray(f) for f in FILES}


def detect_all(images: dict[str, np.ndarray], config: DetectorConfig | None = None):
    out = []
    for name, img in images.items():
        d = find_corners(img, BOARD, config)
        assert d is not None, f"board not found in {name}"
        out.append((name, d))
    return out


@pytest.fixture(scope="module")
def default_views(images):
    return detect_all(images)


def test_opencv_settings_reproduce_opencvs_published_calibration(images, reference):
    """With OpenCV's sample settings (fixed 11 px subpix window, all views kept) we must
    land on OpenCV's own numbers: the tolerances of the data README."""
    views = detect_all(images, DetectorConfig(subpix_window=11))
    r = calibrate(views, BOARD, CalibrationConfig(reject_outliers=False))
    c = r.camera
    assert abs(c.fx - reference["fx"]) < 1.0 and abs(c.fy - reference["fy"]) < 1.0
    assert abs(c.cx - reference["cx"]) < 1.5 and abs(c.cy - reference["cy"]) < 1.5
    assert abs(r.rms_px - reference["rms"]) < 0.02
    errs = np.array([v.error_px for v in r.views])
    np.testing.assert_allclose(errs, reference["per_view"], atol=0.05)
    assert r.worst_view.name == "left02.jpg"
    assert r.worst_view.error_px > 3 * np.median(errs)  # the outlier the README names
    # with rejection on, that outlier is the one view dropped
    r2 = calibrate(views, BOARD, CalibrationConfig())
    assert [v.name for v in r2.rejected_views] == ["left02.jpg"]
    assert "rejected as an outlier" in r2.rejected_views[0].note
    assert r2.rms_px < r.rms_px


def test_default_pipeline_converges_close_to_the_reference(default_views, reference):
    r = calibrate(default_views, BOARD)
    c = r.camera
    assert r.rms_px < 0.5
    assert len(r.used_views) == 13
    # The adaptive subpix window removes the bias of left02's first column (see the next
    # test), which moves f by about 0.5 % from OpenCV's figure, inside the principal point's 1.5 px.
    for k in ("fx", "fy"):
        assert abs(getattr(c, k) / reference[k] - 1.0) < 0.006, k
    assert abs(c.cx - reference["cx"]) < 1.5 and abs(c.cy - reference["cy"]) < 2.0
    assert abs(c.D[0] - reference["D"][0]) < 0.03  # k1, the dominant barrel term


def test_left02_first_column_is_what_pulls_opencvs_reference(images):
    """left02's outlier error is a refinement artefact: an 11 px window on its steep,
    foreshortened first column reaches the board edge. Our adaptive window fixes it."""
    fixed = find_corners(images["left02.jpg"], BOARD, DetectorConfig(subpix_window=11))
    adaptive = find_corners(images["left02.jpg"], BOARD)
    assert adaptive.subpix_half_window < 11
    diff = np.linalg.norm(fixed.corners - adaptive.corners, axis=1).reshape(6, 9)
    # the corners that move are exactly one outer column of the grid (the board edge nearest
    # the camera's left in this view); every other corner stays within 0.2 px
    edge = 0 if diff[:, 0].mean() > diff[:, -1].mean() else -1
    assert diff[:, edge].max() > 4.0 and np.all(diff[:, edge] > 1.0), diff.round(2)
    rest = np.delete(diff, 0 if edge == 0 else 8, axis=1)
    assert rest.max() < 0.2, diff.round(2)


def test_calibration_is_stable_when_views_are_dropped(default_views):
    full = calibrate(default_views, BOARD).camera
    names = [n for n, _ in default_views]
    for drop in (("left01.jpg", "left05.jpg", "left09.jpg"), ("left03.jpg", "left07.jpg", "left12.jpg"),
                 ("left02.jpg", "left11.jpg", "left14.jpg")):
        assert set(drop) <= set(names)
        sub = calibrate([v for v in default_views if v[0] not in drop], BOARD).camera
        # (with OpenCV's fixed 11 px window, dropping left02 alone moves f by 0.35 %)
        assert abs(sub.fx / full.fx - 1) < 0.003 and abs(sub.fy / full.fy - 1) < 0.003, drop
        assert abs(sub.cx - full.cx) < 1.5 and abs(sub.cy - full.cy) < 1.5, drop


def test_sb_detector_agrees_with_the_classic_one(images, default_views):
    sb = detect_all(images, DetectorConfig("sb"))
    for (n1, a), (n2, b) in zip(default_views, sb, strict=True):
        assert n1 == n2 and a.corners.shape == b.corners.shape
        assert np.median(np.linalg.norm(a.corners - b.corners, axis=1)) < 0.5, n1  # same order, same corners
    r_sb = calibrate(sb, BOARD)
    r_cl = calibrate(default_views, BOARD)
    assert r_sb.rms_px < 0.5
    assert abs(r_sb.camera.fx / r_cl.camera.fx - 1) < 0.01


def test_fast_check_keeps_every_real_board_and_rejects_an_empty_frame(images, default_views):
    fast = detect_all(images, DetectorConfig(fast_check=True))
    for (n1, a), (n2, b) in zip(default_views, fast, strict=True):
        assert n1 == n2
        np.testing.assert_allclose(a.corners, b.corners)  # the check only gates; corners are the same
    blank = cv2.GaussianBlur(images["left01.jpg"], (0, 0), 25)  # the scene without any corner
    assert not cv2.checkChessboard(blank, BOARD.pattern_size)
    assert find_corners(blank, BOARD, DetectorConfig(fast_check=True)) is None
    assert find_corners(blank, BOARD, DetectorConfig("sb", fast_check=True)) is None


def test_fisheye_model_converges_on_the_real_views(default_views):
    r = calibrate(default_views, BOARD, CalibrationConfig(model="fisheye"))
    pin = calibrate(default_views, BOARD).camera
    assert r.camera.distortion_model == "equidistant" and r.camera.D.size == 4
    assert r.rms_px < 0.5
    assert abs(r.camera.fx / pin.fx - 1) < 0.01


def test_a_wrong_pattern_size_is_explained(images):
    img = images["left01.jpg"]
    assert find_corners(img, ChessboardTarget(8, 6, 0.025)) is None
    assert guess_pattern_size(img) == (9, 6)


def test_selector_keeps_views_that_add_coverage(default_views):
    """ROS's rule: a view whose (X, Y, Size, Skew) is within 0.2 (L1) of a kept one is dropped."""
    sel = SampleSelector()
    kept = []
    for name, d in default_views + default_views:  # the same views twice: none of the repeats may be kept
        p = view_params(d.corners, d.pattern_size, d.image_size)
        if sel.consider(p):
            kept.append(name)
    assert 3 <= len(kept) <= 13 and len(kept) == len(set(kept))
    params = [view_params(d.corners, d.pattern_size, d.image_size) for n, d in default_views if n in kept]
    for i, a in enumerate(params):
        for b in params[:i]:
            assert a.distance(b) > 0.2


def test_collector_and_checks_on_the_real_set(images):
    c = ViewCollector(BOARD)
    for name, img in images.items():
        assert c.add(name, img).kept
    run = finish(c)
    codes = {w.code for w in run.warnings}
    # OpenCV's set stays near the centre of the frame at arm's length: the checks say so
    assert "corners_uncovered" in codes
    assert "few_views" not in codes and "small_board" not in codes and "steep" not in codes
    assert "fronto_parallel" not in codes
