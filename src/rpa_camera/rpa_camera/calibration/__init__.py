"""Camera calibration from chessboard views, with a quality report and automatic advice.

No ROS here (the live-topic mode imports rclpy only in :mod:`.live`). The parts:

- :mod:`.detect`: corners (classic + cornerSubPix, or findChessboardCornersSB; fast check);
- :mod:`.coverage`: ROS camera_calibration's X / Y / Size / Skew and its sample selection;
- :mod:`.solve`: plumb_bob or fisheye calibration, per-view errors, outlier rejection;
- :mod:`.checks`: the thesis's failure modes as warnings with advice;
- :mod:`.pipeline`: frames -> views -> calibration -> warnings;
- :mod:`.report`: camera_info YAML, JSON report, coverage / error / undistortion PNGs;
- :mod:`.sources`: image folders and video files; :mod:`.synthetic`: rendered sets;
- :mod:`.cli`: the ``calibrate_camera`` executable.

Typical use::

    from rpa_camera.calibration import pipeline, sources
    from rpa_camera.target import ChessboardTarget

    run = pipeline.run(sources.iter_folder("calib/"), ChessboardTarget(9, 6, 0.025))
    run.result.camera.save("camera_info.yaml")   # a CameraModel
    for w in run.warnings:
        print(w)
"""

from rpa_camera.calibration.checks import CalibrationWarning, CheckThresholds, check_calibration
from rpa_camera.calibration.coverage import SampleSelector, ViewParams, coverage_progress, view_params
from rpa_camera.calibration.detect import Detection, DetectorConfig, find_corners
from rpa_camera.calibration.pipeline import CalibrationRun, ViewCollector, run
from rpa_camera.calibration.solve import CalibrationConfig, CalibrationResult, ViewResult, calibrate

__all__ = [
    "CalibrationConfig",
    "CalibrationResult",
    "CalibrationRun",
    "CalibrationWarning",
    "CheckThresholds",
    "Detection",
    "DetectorConfig",
    "SampleSelector",
    "ViewCollector",
    "ViewParams",
    "ViewResult",
    "calibrate",
    "check_calibration",
    "coverage_progress",
    "find_corners",
    "run",
    "view_params",
]
