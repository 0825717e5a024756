"""ChArUco targets: the pattern against OpenCV's own drawing, the nested pad's layout, the renderer's
pads against OpenCV's plain CharucoDetector, and calibration from partial ChArUco views."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from rpa_common.geometry import Pose, look_at

from rpa_camera.camera_model import CameraModel
from rpa_camera.errors import TargetError
from rpa_camera.target import PAD_DEFAULTS, CharucoTarget, charuco_pad, nested_pad
from rpa_sim.render import SimCamera

CAMERA = CameraModel.from_fov(1280, 720, 70.0, D=(-0.25, 0.05, 0.0, 0.0, 0.0))


@pytest.mark.parametrize("board", [CharucoTarget(5, 4, 0.04, 0.03, border_m=0.0),
                                   CharucoTarget(6, 7, 0.05, 0.035, "DICT_5X5_100", first_id=7, border_m=0.0)])
def test_reflectance_is_opencvs_generated_board(board):
    px = 200  # per square (every marker cell a whole number of pixels); sample at pixel centres
    img = board.cv_board().generateImage((board.squares_x * px, board.squares_y * px), marginSize=0, borderBits=1)
    sq = board.square_size_m
    xs = (np.arange(board.squares_x * px) + 0.5) / px * sq - sq
    ys = (np.arange(board.squares_y * px) + 0.5) / px * sq - sq
    r = board.reflectance(xs[None, :], ys[:, None])
    assert np.mean((r > 0.5) != (img > 128)) == 0.0
    # corner ids: OpenCV's chessboard corners, shifted to the first inner corner
    np.testing.assert_allclose(board.object_points, np.asarray(board.cv_board().getChessboardCorners()) - [sq, sq, 0],
                               atol=1e-7)


def test_nested_pad_layout():
    pad = nested_pad()
    outer, inner = pad.levels
    assert pad.size_m == pytest.approx((1.02, 1.02))
    assert set(outer.board.marker_ids).isdisjoint(inner.board.marker_ids)
    assert inner.board.first_id == 32 and inner.board.marker_ids[-1] == 49
    # the inner board is centred: its corner grid's centre is the pad's centre
    np.testing.assert_allclose(inner.origin_m + inner.board.center, pad.center, atol=1e-12)
    np.testing.assert_allclose(pad.object_points[inner.index], inner.board.corner_points + inner.origin_m, atol=1e-12)
    # the 3 x 3 large-board corners around the centre are overprinted: 49 - 9 + 25
    assert (outer.index >= 0).sum() == 40 and pad.n_corners == 65
    kept = pad.object_points[outer.index[outer.index >= 0]]
    assert np.all(np.max(np.abs(kept[:, :2] - pad.center[:2]), axis=1) > 0.12 + 1e-9)
    # what it prints over the centre is the inner board's pattern
    x = pad.center[0] + np.linspace(-0.1, 0.1, 41)
    y = pad.center[1] + 0.013
    np.testing.assert_array_equal(pad.reflectance(x, y),
                                  inner.board.reflectance(x - inner.origin_m[0], y - inner.origin_m[1]))
    assert charuco_pad(*PAD_DEFAULTS.values()) == pad


@pytest.mark.parametrize("kw, match", [({"marker_size_m": 0.2}, "smaller"), ({"dictionary": "DICT_9X9"}, "unknown"),
                                       ({"inner_square_size_m": 0.15, "inner_marker_size_m": 0.1}, "fit"),
                                       ({"squares_x": 20, "squares_y": 20}, "ids")])
def test_bad_pads_raise(kw, match):
    with pytest.raises(TargetError, match=match):
        nested_pad(**kw)


def _opencv_charuco(gray: np.ndarray, board: CharucoTarget) -> tuple[np.ndarray, np.ndarray]:
    """Plain OpenCV (the tutorial's CharucoDetector), ids and corner pixels."""
    cc, ci, _, _ = cv2.aruco.CharucoDetector(board.cv_board()).detectBoard(gray)
    if ci is None:
        return np.zeros(0, int), np.zeros((0, 2))
    return np.asarray(ci).reshape(-1), np.asarray(cc, float).reshape(-1, 2)


@pytest.mark.parametrize("height_m", [3.5, 0.8, 0.18])
def test_rendered_pad_corners_match_the_truth(height_m):
    pad = nested_pad()
    sim = SimCamera(CAMERA, pad, supersampling=2)
    cam = look_at(pad.center + np.array([0.07 * height_m, -0.05 * height_m, -height_m]),
                  pad.center + np.array([0.01, 0.0, 0.0]),
                  up=(0.0, -1.0, 0.0))
    f = sim.frame_at_pose(cam.inverse())
    gray = cv2.cvtColor(f.image, cv2.COLOR_BGR2GRAY)
    found = 0
    for lv in pad.levels:
        ids, px = _opencv_charuco(gray, lv.board)
        keep = lv.index[ids] >= 0 if ids.size else np.zeros(0, bool)
        rows = lv.index[ids[keep]]
        if rows.size:
            err = np.linalg.norm(px[keep] - f.corners_px[rows], axis=1)
            assert np.median(err) < 0.1 and err.max() < 0.5, (height_m, lv.board.first_id, err.max())
        found += rows.size
    assert found >= 8
    if height_m < 0.2:  # the pad overflows the frame: a partial view, of the small board
        assert not f.in_view and found < pad.n_corners


def test_calibration_from_partial_charuco_views_recovers_the_intrinsics():
    from rpa_camera.calibration.charuco import calibrate_charuco, find_charuco_corners

    board = CharucoTarget(10, 7, 0.04, 0.03, border_m=0.01)
    truth = CameraModel.from_fov(960, 540, 70.0, D=(-0.2, 0.04, 0.0, 0.0, 0.0))
    sim = SimCamera(truth, board, supersampling=2)
    rng = np.random.default_rng(3)
    views, partial = [], 0
    for k in range(14):
        d = rng.uniform(0.25, 0.5)
        aim = board.center + np.array([rng.uniform(-0.12, 0.12), rng.uniform(-0.08, 0.08), 0.0])
        eye = aim + d * np.array([rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), -1.0])
        f = sim.frame_at_pose(look_at(eye, aim, up=(0.0, -1.0, 0.0)).inverse())
        det = find_charuco_corners(f.image, board)
        assert det is not None, k
        np.testing.assert_allclose(det.object_points, board.object_points[det.ids])
        # OpenCV's own matching of ChArUco ids to board points (its origin: one square up-left of ours)
        ref, _ = board.cv_board().matchImagePoints(det.corners.astype(np.float32).reshape(-1, 1, 2),
                                                   det.ids.astype(np.int32).reshape(-1, 1))
        np.testing.assert_allclose(det.object_points, ref.reshape(-1, 3) - [0.04, 0.04, 0.0], atol=1e-6)
        assert np.median(np.linalg.norm(det.corners - f.corners_px[det.ids], axis=1)) < 0.1
        partial += not f.in_view
        views.append((f"v{k}", det))
    assert partial >= 5  # views where the board overflows the frame are used too
    res = calibrate_charuco(views, board)
    K, D = res.camera.K, res.camera.dist_coeffs
    assert K[0, 0] == pytest.approx(truth.fx, rel=2e-3) and K[1, 1] == pytest.approx(truth.fy, rel=2e-3)
    assert K[0, 2] == pytest.approx(truth.cx, abs=1.5) and K[1, 2] == pytest.approx(truth.cy, abs=1.5)
    assert D[0] == pytest.approx(-0.2, abs=0.01)
    assert res.rms < 0.2


def test_no_charuco_view_is_refused():
    from rpa_camera.calibration.charuco import find_charuco_corners

    assert find_charuco_corners(np.full((200, 300), 128, np.uint8), nested_pad()) is None
    pose = Pose(np.eye(3), [0.0, 0.0, 50.0])  # far too small to read any marker
    img = SimCamera(CAMERA, nested_pad(), supersampling=1).frame_at_pose(pose).image
    assert find_charuco_corners(img, nested_pad()) is None


def test_calibrate_camera_cli_with_charuco(tmp_path, capsys):
    from rpa_camera.calibration.cli import main

    board = CharucoTarget(10, 7, 0.04, 0.03)
    truth = CameraModel.from_fov(640, 360, 70.0, D=(-0.2, 0.04, 0.0, 0.0, 0.0))
    sim = SimCamera(truth, board, supersampling=2)
    rng = np.random.default_rng(5)
    folder = tmp_path / "views"
    folder.mkdir()
    for k in range(12):
        aim = board.center + np.array([rng.uniform(-0.1, 0.1), rng.uniform(-0.06, 0.06), 0.0])
        eye = aim + rng.uniform(0.25, 0.45) * np.array([rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), -1.0])
        cv2.imwrite(str(folder / f"v{k:02d}.png"),
                    sim.frame_at_pose(look_at(eye, aim, up=(0.0, -1.0, 0.0)).inverse()).image)
    out = tmp_path / "cam.yaml"
    assert main([str(folder), "--charuco", "10x7", "--square-size-m", "0.04", "--marker-size-m", "0.03",
                 "-o", str(out), "-q"]) == 0
    assert "ChArUco views" in capsys.readouterr().out
    cam = CameraModel.load(out)
    assert cam.fx == pytest.approx(truth.fx, rel=5e-3) and cam.cx == pytest.approx(truth.cx, abs=2.0)
    # a bad board: one line, exit 2
    assert main([str(folder), "--charuco", "10x7", "--square-size-m", "0.04", "--marker-size-m", "0.05",
                 "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "marker_size_m" in err[0]


def test_sim_source_draws_the_charuco_pad_of_its_parameters():
    from rpa_camera.camera_sources.base import OutputFormat
    from rpa_camera.errors import CameraSourceError
    from rpa_camera.target_params import TARGET_PARAMETERS
    from rpa_sim.camera_source import SimSource

    src = SimSource(10.0, OutputFormat(320, 180), trajectory="landing", supersampling=1, target_type="charuco",
                    charuco_inner_squares=0, charuco_square_size_m=0.1, charuco_marker_size_m=0.07)
    assert src.sim.target == CharucoTarget(8, 8, 0.1, 0.07, "DICT_4X4_100", border_m=0.03)
    # the node parameters' defaults are the nested pad
    defaults = {**{q.name: q.default for q in TARGET_PARAMETERS}, "target_type": "charuco"}
    assert SimSource(10.0, OutputFormat(160, 90), supersampling=1, **defaults).sim.target == nested_pad()
    with pytest.raises(CameraSourceError, match="charuco_squares"):
        SimSource(10.0, OutputFormat(160, 90), supersampling=1, charuco_squares=3)
    with pytest.raises(CameraSourceError, match="smaller"):
        SimSource(10.0, OutputFormat(160, 90), supersampling=1, target_type="charuco", charuco_marker_size_m=0.5)
