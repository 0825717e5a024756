"""The VPS core (no ROS): chessboard detection with tracking, pose, covariance, gates, frames.

- :mod:`rpa_vps.vps.detector`  -- ROI / downscaled / full-frame chessboard search, corner order.
- :mod:`rpa_vps.vps.pose`      -- undistortion, IPPE + LM, the planar ambiguity, the 6x6 covariance.
- :mod:`rpa_vps.vps.frames`    -- target, board, map, camera and base_link frames; covariance propagation.
- :mod:`rpa_vps.vps.pipeline`  -- :class:`VpsPipeline`: one stream's track, gates and reset counter.
- :mod:`rpa_vps.vps.baseline`  -- the thesis's pipeline, for the benchmark.
"""

from rpa_vps.vps.detector import ChessboardDetector, DetectorConfig, orient_corners
from rpa_vps.vps.frames import FrameChain, pose_from_xyz_rpy_deg
from rpa_vps.vps.pipeline import ACQUIRED, LOST, GateConfig, PipelineConfig, VpsPipeline, VpsResult
from rpa_vps.vps.pose import CovarianceModel, PoseEstimate, nees, pose_error, solve_pose

__all__ = [
    "ACQUIRED", "LOST", "ChessboardDetector", "CovarianceModel", "DetectorConfig", "FrameChain", "GateConfig",
    "PipelineConfig", "PoseEstimate", "VpsPipeline", "VpsResult", "nees", "orient_corners", "pose_error",
    "pose_from_xyz_rpy_deg", "solve_pose",
]
