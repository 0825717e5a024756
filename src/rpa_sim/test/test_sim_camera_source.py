"""The simulated camera as a camera source (``source:=sim``, registered with camera_node through the ament
index): frames with their own ground truth, on the sim clock or on wall time, and bad settings refused."""

from __future__ import annotations

import time

import cv2
import numpy as np
import pytest

from rpa_camera.camera_sources import SourceConfig, open_source, registered_sources, source_kind
from rpa_camera.errors import CameraSourceError
from rpa_sim.camera_source import SimSource


def test_sim_is_registered_with_camera_node_through_the_ament_index() -> None:
    reg = registered_sources()
    assert reg["sim"].package == "rpa_sim" and reg["sim"].target == "rpa_sim.camera_source:SimSource"
    assert source_kind("sim") == source_kind("SIM") == "sim"
    with open_source(SourceConfig("sim", fps=10, width=160, height=90, options={"supersampling": 1})) as src:
        assert type(src) is SimSource


# ---- the simulated camera -----------------------------------------------------------------------------------
def test_sim_frames_carry_their_own_ground_truth() -> None:
    # A moving camera: the corners detected in frame k must be where frame k's ground truth puts them.
    cfg = SourceConfig("sim", fps=30, width=640, height=360, encoding="mono8",
                       options={"trajectory": "circle", "period_s": 1.0, "timing": "sim_time", "board_inner_cols": 7,
                            "board_inner_rows": 5, "board_square_size_m": 0.05})
    with open_source(cfg) as src:
        frames = [src.next_frame() for _ in range(4)]
        model = src.camera_model()
    assert (model.width, model.height) == (640, 360)
    assert src.timing == "sim_time"
    for k, f in enumerate(frames):
        assert f.index == k and f.image.shape == (360, 640)
        assert f.stamp_ns - frames[0].stamp_ns == round(k / 30 * 1e9)  # the sim clock, exactly
        gt = f.ground_truth
        assert gt.t == pytest.approx(k / 30)
        found, corners = cv2.findChessboardCorners(f.image, (7, 5))
        assert found
        corners = cv2.cornerSubPix(f.image, corners, (5, 5), (-1, -1),
                                   (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-3))
        obj = np.array([[c * 0.05, r * 0.05, 0.0] for r in range(5) for c in range(7)])
        expect, _ = cv2.projectPoints(obj, gt.T_target_in_cam.rvec, gt.T_target_in_cam.t, model.K, model.dist_coeffs)
        d = np.linalg.norm(corners.reshape(-1, 2) - expect.reshape(-1, 2), axis=1)
        d_rev = np.linalg.norm(corners.reshape(-1, 2)[::-1] - expect.reshape(-1, 2), axis=1)
        assert min(d.max(), d_rev.max()) < 0.5, (k, d.max(), d_rev.max())
    # and the scene really moved between frames, so an off-by-one frame would have failed above
    moved_px = np.abs(frames[3].ground_truth.corners_px - frames[0].ground_truth.corners_px).max()
    assert moved_px > 4.0  # about 2 px per frame at the outer corners


def test_sim_realtime_never_hands_out_a_frame_before_its_stamp() -> None:
    cfg = SourceConfig("sim", fps=20, width=320, height=180, options={"timing": "realtime"})
    with open_source(cfg) as src:
        out = []
        for _ in range(6):
            f = src.next_frame()
            if f is not None:
                out.append((f, time.time_ns()))
    assert out
    for f, handed_out in out:
        assert handed_out >= f.stamp_ns - 2_000_000  # shown at (not before) its instant; 2 ms clock slack
    s = src.snapshot()
    assert s.frames + s.drops >= len(out)
    ks = [f.index for f, _ in out]
    assert ks == sorted(set(ks))


def test_sim_rejects_bad_settings() -> None:
    with pytest.raises(CameraSourceError, match="unknown trajectory"):
        open_source(SourceConfig("sim", options={"trajectory": "loop-the-loop"}))
    with pytest.raises(CameraSourceError, match=r"sim: .*distortion"):
        open_source(SourceConfig("sim", width=160, height=90, options={"distortion": [0.1, 0.2]}))


def test_a_covered_lens_gives_dark_frames_until_uncovered() -> None:
    # sim_lens_covered (live in camera_node): the camera-loss flights' cover, frames dark and nothing in view
    cfg = SourceConfig("sim", fps=30, width=320, height=180, encoding="mono8",
                       options={"timing": "sim_time", "supersampling": 1})
    with open_source(cfg) as src:
        seen = src.next_frame()
        src.set_live("lens_covered", True)
        frames = [src.next_frame() for _ in range(4)]  # the renderer works up to two frames ahead
        dark = frames[-1]
        src.set_live("lens_covered", False)
        back = [src.next_frame() for _ in range(4)][-1]
        with pytest.raises(CameraSourceError, match="no live parameter"):
            src.set_live("nonsense", 1)
    assert seen.ground_truth.in_view and seen.image.std() > 30
    assert dark.image.max() < 20 and not dark.ground_truth.in_view and not dark.ground_truth.corners_visible.any()
    assert back.ground_truth.in_view and back.image.std() > 30
    assert "sim_lens_covered" in {p.name for p in SimSource.PARAMETERS if getattr(p, "live", False)}


def test_the_sitl_trajectory_needs_its_truth_port() -> None:
    with pytest.raises(CameraSourceError, match="sim_sitl_url"):
        open_source(SourceConfig("sim", fps=30, width=320, height=180, options={"trajectory": "sitl"}))
