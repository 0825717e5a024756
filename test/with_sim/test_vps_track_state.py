"""Track state and reset counter: loss, coasting, re-acquisition and forced re-initialisation."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from rpa_common.geometry import Pose
from rpa_common.rotations import so3_exp

from rpa_camera.camera_model import CameraModel
from rpa_camera.target import ChessboardTarget
from rpa_sim.render import Effects, SimCamera
from rpa_vps.vps import (
    DetectorPath,
    FrameChain,
    GateConfig,
    PipelineConfig,
    Rejection,
    TrackState,
    VpsPipeline,
    VpsResult,
    pose_from_xyz_rpy_deg,
)

BOARD = ChessboardTarget(7, 5, 0.028)
CAMERA = CameraModel.from_fov(640, 360, 70.0, D=(-0.2, 0.04, 0.0, 0.0, 0.0))
DT = 1.0 / 30.0
ACQUIRED, LOST = TrackState.ACQUIRED, TrackState.LOST


@pytest.fixture(scope="module")
def sim() -> SimCamera:
    return SimCamera(CAMERA, BOARD, effects=Effects(noise_sigma_dn=1.5, blur_sigma_px=0.5, seed=2), supersampling=2)


def pose_at(k: int, shift=(0.0, 0.0, 0.0)) -> Pose:
    """A slowly moving board about 0.8 m ahead (1 mm and 0.1 deg per frame)."""
    R = so3_exp([0.2 + 0.002 * k, -0.1, 0.05])
    centre = np.array([0.02 + 0.001 * k, -0.01, 0.8]) + shift
    return Pose(R, centre - R @ BOARD.center)


def gray_of(sim, pose: Pose | None, k: int) -> np.ndarray:
    if pose is None:  # the board has left the view: an empty frame
        return np.full((CAMERA.height, CAMERA.width), 110, np.uint8)
    return cv2.cvtColor(sim.frame_at_pose(pose, t=k * DT).image, cv2.COLOR_BGR2GRAY)


def new_pipeline(**gates) -> VpsPipeline:
    chain = FrameChain(BOARD, pose_from_xyz_rpy_deg((0, 0, 0), (180, 0, -90)))
    return VpsPipeline(BOARD, chain, PipelineConfig(gates=GateConfig(**gates), track_timeout_s=0.2))


def test_first_acquisition_keeps_zero_then_loss_and_reacquisition_increment(sim):
    pipe = new_pipeline()
    states, counters, detected = [], [], []
    # 0-4 board, 5-14 no board (0.33 s > 0.2 s timeout), 15-19 board, 20-29 gone, 30-32 back
    schedule = [True] * 5 + [False] * 10 + [True] * 5 + [False] * 10 + [True] * 3
    for k, visible in enumerate(schedule):
        r = pipe.process(gray_of(sim, pose_at(k) if visible else None, k), CAMERA, k * DT)
        states.append(r.track_state)
        counters.append(r.reset_counter)
        detected.append(r.detected)
    assert detected == schedule
    assert states[0] == ACQUIRED and counters[:5] == [0] * 5
    # coasting: still acquired right after the board disappears, lost once the timeout passed
    assert states[5] == ACQUIRED
    assert states[14] == LOST
    assert counters[15] == 1 and states[15] == ACQUIRED
    assert states[29] == LOST
    assert counters[30:] == [2, 2, 2]


def test_short_dropout_within_timeout_does_not_reset(sim):
    pipe = new_pipeline()
    schedule = [True] * 5 + [False] * 3 + [True] * 5  # a 0.1 s gap < 0.2 s timeout
    out = [pipe.process(gray_of(sim, pose_at(k) if v else None, k), CAMERA, k * DT) for k, v in enumerate(schedule)]
    assert [r.track_state for r in out] == [ACQUIRED] * len(schedule)
    assert {r.reset_counter for r in out} == {0}
    assert out[8].detected


def test_pose_jump_is_gated_then_the_track_restarts(sim):
    """The board jumps 30 cm between frames and stays there: gated, then a re-initialisation."""
    pipe = new_pipeline(max_jump_m=0.05, max_speed_mps=1.0, reinit_after=3)
    out = []
    for k in range(12):
        shift = (0.3, 0.0, 0.3) if k >= 5 else (0.0, 0.0, 0.0)
        out.append(pipe.process(gray_of(sim, pose_at(k, shift), k), CAMERA, k * DT))
    assert all(r.detected for r in out[:5])
    assert [r.rejected_reason for r in out[5:7]] == ["position_jump"] * 2
    assert not out[5].detected and out[5].track_state == ACQUIRED and out[5].reset_counter == 0
    assert out[7].detected and out[7].reset_counter == 1  # the third consistent jump re-initialises
    assert all(r.detected and r.reset_counter == 1 for r in out[8:])


def test_reprojection_gate_rejects_a_bad_fit(sim):
    pipe = new_pipeline(max_reprojection_px=0.01)  # no real fit is this good
    r = pipe.process(gray_of(sim, pose_at(0), 0), CAMERA, 0.0)
    assert not r.detected and r.rejected_reason == "reprojection_error"
    assert r.estimate is not None and r.estimate.rms_px > 0.01
    assert r.track_state == LOST


def test_tracking_uses_the_roi_after_acquisition(sim):
    pipe = new_pipeline()
    paths = [pipe.process(gray_of(sim, pose_at(k), k), CAMERA, k * DT).detector_path for k in range(4)]
    assert paths[0] in (DetectorPath.GUIDED, DetectorPath.DOWNSCALED)
    assert paths[1:] == [DetectorPath.ROI] * 3
    assert all(isinstance(p, DetectorPath) for p in paths)


def test_the_gate_only_checks_and_the_track_decides_after(sim):
    """``_gate`` changes nothing however often it is asked; only ``process`` counts the jumps."""
    pipe = new_pipeline(max_jump_m=0.05, max_speed_mps=1.0, reinit_after=2)
    for k in range(3):
        assert pipe.process(gray_of(sim, pose_at(k), k), CAMERA, k * DT).detected
    jumped = pipe.process(gray_of(sim, pose_at(3, (0.3, 0.0, 0.3)), 3), CAMERA, 3 * DT)
    assert jumped.rejected is Rejection.POSITION_JUMP and jumped.rejected_reason == "position_jump"
    before = (pipe.state, pipe.reset_counter, pipe._jump_rejects, pipe._last, pipe._last_stamp)
    for _ in range(5):
        assert pipe._gate(jumped.estimate, 4 * DT) is Rejection.POSITION_JUMP
    assert (pipe.state, pipe.reset_counter, pipe._jump_rejects, pipe._last, pipe._last_stamp) == before
    # the second jump in a row (reinit_after=2) restarts the track: not refused, a reset
    again = pipe.process(gray_of(sim, pose_at(4, (0.3, 0.0, 0.3)), 4), CAMERA, 4 * DT)
    assert again.detected and again.rejected is None and again.reset_counter == 1


def test_rejection_text_and_counter_names_keep_their_strings():
    """VpsStatus.rejected_reason and vps_node's counters are read by people and by the analysis:
    the enum must give the strings they always were."""
    from rpa_vps.vps_node import Refusal, rejected_counter

    assert [str(r) for r in Rejection] == ["reprojection_error", "position_jump", "rotation_jump", "pose"]
    assert [str(r) for r in Refusal] == ["bad_camera_info", "no_camera_info", "bad_image", "size_mismatch"]
    solver = VpsResult(0.0, rejected=Rejection.POSE, rejected_detail="degenerate: 3 points in a line")
    assert solver.rejected_reason == "pose: degenerate: 3 points in a line"
    assert rejected_counter(solver) == "rejected_pose"
    gated = VpsResult(0.0, rejected=Rejection.ROTATION_JUMP)
    assert gated.rejected_reason == "rotation_jump" and rejected_counter(gated) == "rejected_rotation_jump"
    assert VpsResult(0.0).rejected_reason == "" and VpsResult(0.0).detector_path is None


def test_enum_values_are_the_ones_the_vps_status_message_documents():
    """The interface's own comments (rpa_interfaces/msg/VpsStatus.msg) are the reference."""
    import re
    from pathlib import Path

    from ament_index_python.packages import get_package_share_directory

    text = (Path(get_package_share_directory("rpa_interfaces")) / "msg" / "VpsStatus.msg").read_text()
    documented = {m.group(1): set(re.findall(r'"([a-z_]+)"', m.group(2)))
                  for m in re.finditer(r"^string (\w+)\s+#(.*)$", text, re.MULTILINE)}
    assert documented["track_state"] == {str(s) for s in TrackState}
    assert documented["detector_path"] == {str(p) for p in DetectorPath}
