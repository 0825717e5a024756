"""calibrate_camera's report carries the intrinsics' 1-sigma (``camera.std``); vps_node reads fx fy cx cy from it
(its ``calibration_report`` parameter). A report that cannot give them is one readable ValueError line."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from rpa_camera.calibration.cli import main
from rpa_camera.calibration.report import read_intrinsics_std
from rpa_camera.target import ChessboardTarget

REPO = Path(__file__).resolve().parents[3]
DATA = REPO.parent / "shared" / "data" / "opencv_calib" / "samples_data"
LEFT = sorted(DATA.glob("left[0-9]*.jpg"))


@pytest.mark.skipif(len(LEFT) < 10, reason=f"OpenCV's left*.jpg views not found in {DATA}")
def test_the_report_gives_opencvs_intrinsics_sigma(tmp_path: Path) -> None:
    views = tmp_path / "views"
    views.mkdir()
    for p in LEFT:
        shutil.copy(p, views / p.name)
    out = tmp_path / "left.yaml"
    assert main([str(views), "--pattern", "9x6", "--square-size-m", "0.025", "--no-plots", "-q", "-o", str(out)]) == 0
    sigma = read_intrinsics_std(tmp_path / "left_report.json")
    # the reference: plain calibrateCameraExtended on the same views (found the plain OpenCV way)
    board, obj, img, size = ChessboardTarget(9, 6, 0.025), [], [], None
    for p in LEFT:
        g = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
        size = g.shape[::-1]
        ok, c = cv2.findChessboardCorners(g, board.pattern_size)
        if ok:
            c = cv2.cornerSubPix(g, c, (5, 5), (-1, -1), (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01))
            obj.append(board.object_points.astype(np.float32))
            img.append(c)
    std = cv2.calibrateCameraExtended(obj, img, size, None, None)[5].ravel()[:4]
    # the same order of magnitude (detector and outlier settings differ a little), and all positive
    assert all(s > 0 for s in sigma)
    np.testing.assert_allclose(sigma, std, rtol=0.5)


def _report(tmp_path: Path, camera) -> Path:
    p = tmp_path / "r.json"
    p.write_text(json.dumps({"camera": camera}))
    return p


@pytest.mark.parametrize("case, expect", [
    ("missing", "cannot read calibration report"),
    ("not_json", "is not JSON"),
    ("no_std", "has no camera.std"),
    ("fisheye", "has no camera.std"),
    ("partial", "needs numbers fx, fy, cx, cy"),
    ("negative", "must be finite and >= 0"),
])
def test_a_report_without_usable_sigma_is_one_readable_error(tmp_path: Path, case: str, expect: str) -> None:
    if case == "missing":
        path = tmp_path / "nope.json"
    elif case == "not_json":
        path = tmp_path / "r.json"
        path.write_text("camera: {fx: 1}\n")
    else:
        camera = {"no_std": {"fx": 500.0}, "fisheye": {"fx": 500.0, "std": None},
                  "partial": {"std": {"fx": 0.5, "fy": 0.5}},
                  "negative": {"std": {"fx": 0.5, "fy": 0.5, "cx": -1.0, "cy": 0.3}}}[case]
        path = _report(tmp_path, camera)
    with pytest.raises(ValueError) as exc:
        read_intrinsics_std(path)
    assert expect in str(exc.value) and "\n" not in str(exc.value)
