"""The VPS core (no ROS): chessboard detection with tracking, pose, covariance, gates, frames.

- :mod:`rpa_vps.vps.detector`  -- ROI / guided / downscaled chessboard search, corner order.
- :mod:`rpa_vps.vps.pose`      -- undistortion, IPPE + LM, the planar ambiguity, the 6x6 covariance.
- :mod:`rpa_vps.vps.frames`    -- target, board, map, camera and base_link frames; covariance propagation.
- :mod:`rpa_vps.vps.pipeline`  -- :class:`VpsPipeline`: one stream's track, gates and reset counter.
- :mod:`rpa_vps.vps.baseline`  -- the thesis's pipeline, for the benchmark.
"""

from rpa_vps.vps.detector import ChessboardDetector, DetectorConfig, DetectorPath, orient_corners
from rpa_vps.vps.frames import FrameChain, pose_from_xyz_rpy_deg
from rpa_vps.vps.pipeline import GateConfig, PipelineConfig, Rejection, TrackState, VpsPipeline, VpsResult
from rpa_vps.vps.pose import CovarianceModel, PoseEstimate, nees, pose_error, solve_pose

__all__ = [
    "ChessboardDetector", "CovarianceModel", "DetectorConfig", "DetectorPath", "FrameChain", "GateConfig",
    "PipelineConfig", "PoseEstimate", "Rejection", "TrackState", "VpsPipeline", "VpsResult", "nees",
    "orient_corners", "pose_error", "pose_from_xyz_rpy_deg", "solve_pose",
]
