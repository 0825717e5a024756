"""Issue 21 items 1-2: no board in full view is skipped, on non-smooth input too, and the detector's budget
is work, not time, so a slower CPU finds the same boards.

Before issue 21 a frame whose board the track predicted at (or past) the frame's edge was never searched,
a failed whole-frame search was skipped on the next 3 frames, and a CPU-millisecond budget cut off the
full search of a close board (43 ms here, a Pi 4 core 3-4x that): on a 5 fps camera whose views jump,
67 % of the boards in full view gave a pose.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from rpa_common.geometry import Pose

from rpa_camera.camera_model import CameraModel
from rpa_camera.target import ChessboardTarget
from rpa_sim.render import Background, Effects, FunctionTrajectory, SimCamera, nonsmooth
from rpa_sim.render import trajectory as sim_trajectory
from rpa_vps.vps import FrameChain, VpsPipeline, pose_from_xyz_rpy_deg
from rpa_vps.vps.detector import ChessboardDetector, DetectorConfig
from rpa_vps.vps.frames import CAMERA_FORWARD_RPY_DEG
from rpa_vps.vps.pipeline import PipelineConfig

CAMERA = CameraModel.from_fov(1280, 720, 70.0, D=(-0.25, 0.07, 0.0008, -0.0006, -0.012))
BOARD = ChessboardTarget(7, 5, 0.028)
EFFECTS = Effects(blur_sigma_px=0.8, noise_sigma_dn=2.5, jpeg_quality=50, seed=1)


@pytest.fixture(scope="module")
def sim() -> SimCamera:
    return SimCamera(CAMERA, BOARD, effects=EFFECTS, supersampling=1, background=Background("noise", seed=5))


def _pipeline(cpu_time_scale: float = 1.0) -> VpsPipeline:
    return VpsPipeline(BOARD, FrameChain(BOARD, pose_from_xyz_rpy_deg((0, 0, 0), CAMERA_FORWARD_RPY_DEG)),
                       PipelineConfig(detector=DetectorConfig(cpu_time_scale=cpu_time_scale)))


def _run(sim: SimCamera, seq: nonsmooth.Sequence, pipe: VpsPipeline) -> tuple[int, int, list[float]]:
    """(frames with the whole board in view at 0.3-4 m, of those with a pose, the detector's CPU ms)."""
    sim.trajectory = FunctionTrajectory(seq.pose)
    seen = posed = 0
    cpu = []
    for t in seq.times_s:
        f = sim.frame(t)
        res = pipe.process(cv2.cvtColor(f.image, cv2.COLOR_BGR2GRAY), CAMERA, t)
        cpu.append(pipe.detector.last_cpu_ms)
        d = float(np.linalg.norm(f.T_target_in_cam.apply(BOARD.center)))
        if f.in_view and 0.3 <= d <= 4.0:
            seen += 1
            posed += res.detected
    return seen, posed, cpu


def test_sequences_keep_the_whole_board_in_view_and_jump(sim):
    for seq in nonsmooth.sequences(BOARD, CAMERA, scale=0.5):
        sim.trajectory = FunctionTrajectory(seq.pose)
        frames = [sim.frame(t) for t in seq.times_s]
        in_view = [f.in_view for f in frames]
        if seq.name == "return":  # 1 s seen, 1 s away, again
            assert 0.4 < np.mean(in_view) < 0.6
        else:
            assert all(in_view), seq.name
        if seq.name in ("dropped", "return"):  # smooth, with gaps (return: across the gap, checked below)
            continue
        steps = [np.linalg.norm(np.mean(b.corners_px, axis=0) - np.mean(a.corners_px, axis=0))
                 for a, b, va, vb in zip(frames[:-1], frames[1:], in_view[:-1], in_view[1:], strict=True) if va and vb]
        # each sequence moves the board across the image by a third of the frame or more at least once
        assert max(steps) > CAMERA.width / 3.5, (seq.name, max(steps))
    ret = nonsmooth.return_after_gap(BOARD, CAMERA, cycles=2)
    assert np.linalg.norm(ret.pose(0.5).t - ret.pose(2.5).t) > 0.05  # back at another view
    dropped = nonsmooth.dropped(BOARD, CAMERA, n_frames=12)
    assert np.allclose(np.diff(dropped.times_s) * 30.0, [1, 2] * 5 + [1])  # every 3rd frame missing


@pytest.mark.parametrize("name", nonsmooth.SEQUENCES)
def test_every_board_in_full_view_gives_a_pose(sim, name):
    seq = next(s for s in nonsmooth.sequences(BOARD, CAMERA, scale=0.5) if s.name == name)
    seen, posed, _ = _run(sim, seq, _pipeline())
    assert seen >= 12
    # the goal is 99 % (bench_vps, full-length sequences); on these short ones one miss is allowed (before
    # issue 21: 50 % of jumps_5fps, 67 % of jerk)
    assert posed >= seen - 1, f"{name}: {posed} of {seen} frames with the board in full view gave a pose"


def test_a_board_predicted_past_the_frame_edge_is_still_searched(sim):
    f = sim.frame_at_pose(Pose(np.eye(3), np.array([0.0, 0.0, 0.6]) - BOARD.center))
    gray = cv2.cvtColor(f.image, cv2.COLOR_BGR2GRAY)
    det = ChessboardDetector(BOARD)
    past_edge = f.corners_px + np.array([CAMERA.width * 0.55, 0.0])  # the track thinks the board has left the frame
    found = det.detect(gray, past_edge)
    assert det.last_overflow and found is not None
    assert np.abs(np.sort(found.corners, axis=0) - np.sort(f.corners_px, axis=0)).max() < 1.0
    elsewhere = f.corners_px + np.array([-CAMERA.width * 0.25, CAMERA.height * 0.2])  # a wrong but in-frame prediction
    assert det.detect(gray, elsewhere) is not None and not det.last_overflow
    # and a failed search does not make the next frames skip the whole-frame search
    blank = np.full_like(gray, 128)
    assert det.detect(blank) is None
    assert det.detect(gray) is not None


def test_a_cpu_four_and_eight_times_slower_finds_the_same_boards(sim):
    """The slow-CPU seam: the detector's clock times 4 (a Pi 4 core) and 8. No search decision reads it,
    so detection is the same frame by frame, on the thesis rig's approach and on the landing descent."""
    runs = {"approach": sim_trajectory.approach(BOARD, 0.5, 4.0, 4.0),
            "landing": sim_trajectory.landing(BOARD, start_height_m=3.0, end_height_m=0.35, duration_s=4.0)}
    for name, traj in runs.items():
        times = tuple(np.arange(0.0, 4.0, 1 / 15))
        seq = nonsmooth.Sequence(name, times, (-np.inf,), (traj.pose,))
        results = {}
        for scale in (1.0, 4.0, 8.0):
            seen, posed, cpu = _run(sim, seq, _pipeline(scale))
            results[scale] = (seen, posed, float(np.median(cpu)))
        seen, posed, cpu1 = results[1.0]
        assert seen >= 40 and posed >= 0.99 * seen, (name, results)
        for scale in (4.0, 8.0):
            assert results[scale][:2] == (seen, posed), (name, scale, results)
            # what the detector reports is the slow core's time (medians of separate runs: loose)
            assert 0.4 * scale * cpu1 < results[scale][2] < 2.5 * scale * cpu1, (name, scale, results)


def test_the_work_budget_bounds_the_pixels_searched(sim):
    f = sim.frame_at_pose(Pose(np.eye(3), np.array([0.0, 0.0, 0.6]) - BOARD.center))
    gray = cv2.cvtColor(f.image, cv2.COLOR_BGR2GRAY)
    det = ChessboardDetector(BOARD)
    assert det.detect(gray) is not None and 0 < det.last_pixels <= DetectorConfig().budget_px
    tight = ChessboardDetector(BOARD, DetectorConfig(budget_px=5_000))  # less than any window here
    assert tight.detect(gray) is None and tight.last_over_budget and tight.last_pixels <= 5_000
