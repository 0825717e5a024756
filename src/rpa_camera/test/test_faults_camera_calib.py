"""Faults of ``calibrate_camera`` (issue 9): one corrupt file must not abort the run (it is
skipped, reported and listed in the report, as camera_node skips it), and an ``-o`` that
cannot be written fails with one line and exit 2 BEFORE any calibration work.
Real data: OpenCV's ``left*.jpg`` chessboard views from ../shared/data (skipped when absent)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from rpa_camera.calibration.cli import main

REPO = Path(__file__).resolve().parents[3]
DATA = REPO.parent / "shared" / "data" / "opencv_calib" / "samples_data"
LEFT = sorted(DATA.glob("left*.jpg"))
ARGS = ["--pattern", "9x6", "--square-size-m", "0.025", "--no-plots", "-q"]

pytestmark = pytest.mark.skipif(len(LEFT) < 10, reason=f"OpenCV's left*.jpg views not found in {DATA}")


@pytest.fixture
def views(tmp_path: Path) -> Path:
    d = tmp_path / "views"
    d.mkdir()
    for p in LEFT:
        shutil.copy(p, d / p.name)
    return d


def test_one_corrupt_file_is_skipped_reported_and_the_rest_calibrates(views: Path, tmp_path: Path, capsys) -> None:
    good = (views / "left03.jpg").read_bytes()
    (views / "left00.jpg").write_bytes(good[:2000])  # truncated: a copy cut short
    (views / "left10.png").write_bytes(b"\x89PNG\r\n\x1a\n not really")  # garbage
    out = tmp_path / "out" / "left.yaml"
    rc = main([str(views), *ARGS, "-o", str(out)])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    assert "Traceback" not in cap.err
    assert "calibrate_camera: warning: skipped left10.png: cannot decode image" in cap.err
    assert f"calibrated 640x480 pinhole: {len(LEFT)} views" in cap.out  # every good view was used
    assert "calibrate_camera: warning: skipped left00.jpg: cannot decode image" in cap.err
    report = json.loads((tmp_path / "out" / "left_report.json").read_text())
    assert [s["name"] for s in report["skipped_unreadable"]] == ["left00.jpg", "left10.png"]
    assert report["frames"] == len(LEFT)
    assert "skipped 2 unreadable file(s): left00.jpg, left10.png" in cap.out
    assert out.exists()


def test_a_folder_of_only_corrupt_files_is_one_line_exit_2(tmp_path: Path, capsys) -> None:
    d = tmp_path / "bad"
    d.mkdir()
    for name in ("a.jpg", "b.png"):
        (d / name).write_bytes(b"not an image")
    assert main([str(d), *ARGS, "-o", str(tmp_path / "x.yaml")]) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if "error" in line]
    assert len(err) == 1 and err[0].startswith("calibrate_camera: error: none of the 2 image(s)"), err


@pytest.mark.parametrize("kind", ["directory", "under_a_file", "report_is_a_directory"])
def test_an_output_that_cannot_be_written_fails_before_calibrating(views: Path, tmp_path: Path, capsys,
                                                                  kind: str) -> None:
    if kind == "directory":
        out = tmp_path / "outdir"
        out.mkdir()
        expect = "is a directory"
    elif kind == "under_a_file":
        (tmp_path / "afile").write_text("x")
        out = tmp_path / "afile" / "cam.yaml"
        expect = "is not a directory"
    else:
        out = tmp_path / "cam.yaml"
        (tmp_path / "cam_report.json").mkdir()
        expect = "is a directory"
    rc = main([str(views), "--pattern", "9x6", "--square-size-m", "0.025", "-o", str(out)])
    cap = capsys.readouterr()
    assert rc == 2
    err = cap.err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("calibrate_camera: error: ") and expect in err[0], err
    assert "Traceback" not in cap.err
    assert cap.out == ""  # refused before reading a single view (no progress line, no calibration)
