"""Issue 9: one textured frame without a board sent the full-resolution chessboard search into a
run of seconds (49.7 s at 1080p noise); the pipeline's cost per frame is now bounded.

The bound here (300 ms) is generous; ``bench_vps.py`` checks the 100 ms goal. It is on the
process's CPU time, not wall time: what is bounded is the work a frame costs, and other
processes on a shared (or busy companion) machine stretch the wall clock, not the work.
"""

from __future__ import annotations

import time

import cv2
import numpy as np
import pytest
from rpa_common.geometry import Pose
from rpa_common.rotations import so3_exp

from rpa_camera.camera_model import CameraModel
from rpa_camera.target import ChessboardTarget
from rpa_sim.render import Effects, SimCamera
from rpa_vps.vps import FrameChain, VpsPipeline, adversarial, pose_from_xyz_rpy_deg

BOARD = ChessboardTarget(7, 5, 0.028)
BOUND_MS = 300.0


def pipeline() -> VpsPipeline:
    return VpsPipeline(BOARD, FrameChain(BOARD, pose_from_xyz_rpy_deg((0, 0, 0), (0, 0, 0))))


@pytest.mark.parametrize("res", ["1080p", "1440p"])
@pytest.mark.parametrize("kind", ["noise", "checker3", "gravel"])
def test_adversarial_frame_costs_less_than_the_bound(res, kind):
    w, h = adversarial.RESOLUTIONS[res]
    img = {"noise": adversarial.noise, "checker3": adversarial.checker, "gravel": adversarial.gravel}[kind](w, h)
    cam = CameraModel.from_fov(w, h, 70.0)
    worst = 0.0
    for _ in range(2):  # a fresh pipeline: no track, every search path may run
        t0 = time.process_time()
        res_ = pipeline().process(img, cam, 0.0)
        worst = max(worst, (time.process_time() - t0) * 1e3)
        assert not res_.detected
    assert worst < BOUND_MS, f"{kind} at {res}: {worst:.0f} ms"


def test_board_frames_with_adversarial_frames_interleaved_keep_their_poses():
    cam = CameraModel.from_fov(1920, 1080, 70.0, D=(-0.2, 0.04, 0.0, 0.0, 0.0))
    sim = SimCamera(cam, BOARD, effects=Effects(noise_sigma_dn=1.0, seed=2), supersampling=1)
    noise = adversarial.noise(1920, 1080)
    gravel = adversarial.gravel(1920, 1080)
    pipe = pipeline()
    board_frames = poses = 0
    worst = 0.0
    t = 0.0
    last_pose = time.process_time()
    max_gap = 0.0  # CPU time between poses, frames processed back to back
    for k in range(24):
        t += 1 / 30
        if k % 3 == 2:
            img = noise if k % 2 else gravel
        else:
            R = so3_exp([0.1 + 0.01 * k, -0.1, 0.02 * k])
            truth = Pose(R, np.array([0.01 * k, 0.0, 0.9]) - R @ BOARD.center)
            img = cv2.cvtColor(sim.frame_at_pose(truth, t).image, cv2.COLOR_BGR2GRAY)
            board_frames += 1
        t0 = time.process_time()
        res = pipe.process(img, cam, t)
        worst = max(worst, (time.process_time() - t0) * 1e3)
        if k % 3 != 2:
            poses += res.detected
            now = time.process_time()
            if res.detected:
                max_gap = max(max_gap, (now - last_pose) * 1e3)
                last_pose = now
        else:
            assert not res.detected
    assert poses == board_frames
    assert worst < BOUND_MS, f"worst frame {worst:.0f} ms"
    # The goal is 200 ms (checked by the benchmark on a quiet machine); before issue 9 one noise
    # frame here cost seconds, so a gap bound of twice the per-frame bound still catches it.
    assert max_gap < 2 * BOUND_MS, f"longest gap between poses {max_gap:.0f} ms"
