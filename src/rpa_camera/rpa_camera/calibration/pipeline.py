"""From frames to a checked calibration: detection, sample selection, calibration, checks.

:class:`ViewCollector` is the part a folder, a video and a live topic share: it finds the
board in each frame and keeps the view (all of them for a folder of chosen images; for a
stream only those that add coverage, as ROS cameracalibrator does). :func:`run` drives it
over an iterable of frames and then calibrates and checks.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import numpy as np

from rpa_camera.calibration.checks import CalibrationWarning, CheckThresholds, check_calibration
from rpa_camera.calibration.coverage import ParamProgress, SampleSelector, ViewParams, coverage_progress, view_params
from rpa_camera.calibration.detect import Detection, DetectorConfig, find_corners, guess_pattern_size, to_gray8
from rpa_camera.calibration.solve import CalibrationConfig, CalibrationResult, calibrate
from rpa_camera.errors import CalibrationError
from rpa_camera.target import ChessboardTarget

_GUESS_FRAMES = 3


@dataclass
class FrameOutcome:
    name: str
    found: bool
    kept: bool
    params: ViewParams | None = None
    reason: str = ""


@dataclass
class ViewCollector:
    """Detect the board frame by frame and keep the useful views.

    ``select``: keep a view only when it adds coverage (:class:`SampleSelector`);
    ``max_views``: stop keeping views once this many are stored.
    """

    target: ChessboardTarget
    detector: DetectorConfig = field(default_factory=DetectorConfig)
    select: bool = False
    selector: SampleSelector = field(default_factory=SampleSelector)
    max_views: int | None = None
    views: list[tuple[str, Detection]] = field(default_factory=list)
    images: dict[str, np.ndarray] = field(default_factory=dict, repr=False)
    image_size: tuple[int, int] | None = None
    n_frames: int = 0
    n_found: int = 0
    skipped: list[tuple[str, str]] = field(default_factory=list)
    """(name, reason) of the input files that could not be read and were left out."""
    _first_name: str = ""
    _unfound: list[np.ndarray] = field(default_factory=list, repr=False)

    @property
    def full(self) -> bool:
        return self.max_views is not None and len(self.views) >= self.max_views

    def add(self, name: str, image: np.ndarray) -> FrameOutcome:
        gray = to_gray8(image)
        size = (gray.shape[1], gray.shape[0])
        if self.image_size is None:
            self.image_size, self._first_name = size, name
        elif size != self.image_size:
            raise CalibrationError(f"mixed image sizes: {name} is {size[0]}x{size[1]}, {self._first_name} is "
                                   f"{self.image_size[0]}x{self.image_size[1]} (calibrate one camera mode at a time)")
        self.n_frames += 1
        det = find_corners(gray, self.target, self.detector)
        if det is None:
            if len(self._unfound) < _GUESS_FRAMES:
                self._unfound.append(gray)
            return FrameOutcome(name, False, False, reason="no board")
        self.n_found += 1
        params = view_params(det.corners, det.pattern_size, size)
        if self.full:
            return FrameOutcome(name, True, False, params, "enough views")
        if self.select and not self.selector.consider(params, det.corners):
            return FrameOutcome(name, True, False, params, "adds no coverage")
        if not self.select:
            self.selector.kept.append(params)
        self.views.append((name, det))
        self.images[name] = gray
        return FrameOutcome(name, True, True, params)

    def progress(self) -> tuple[list[ParamProgress], bool]:
        return coverage_progress(self.selector.kept)

    def no_board_error(self) -> CalibrationError:
        """The error for a set in which the board was never found, with a hint when a
        board of another size is visible (the usual mistake: squares instead of inner corners)."""
        cols, rows = self.target.pattern_size
        if self.n_frames == 0:
            return CalibrationError("no frames to calibrate from")
        what = f"no {cols}x{rows} chessboard (inner corners) found in any of the {self.n_frames} frame(s)"
        for gray in self._unfound:
            guess = guess_pattern_size(gray)
            if guess and set(guess) != {cols, rows}:
                return CalibrationError(f"{what}, but a {guess[0]}x{guess[1]} board is visible: wrong pattern size? "
                                        f"Pass --pattern {guess[0]}x{guess[1]} (inner corners = squares - 1)")
        return CalibrationError(f"{what}; check --pattern (inner corners, e.g. 9x6 for a 10x7-square board), "
                                "the lighting and that the whole board is in view")


@dataclass
class CalibrationRun:
    result: CalibrationResult
    warnings: list[CalibrationWarning]
    collector: ViewCollector


def finish(collector: ViewCollector, config: CalibrationConfig | None = None,
           thresholds: CheckThresholds | None = None) -> CalibrationRun:
    """Calibrate from the views collected so far and check the set."""
    if not collector.views:
        raise collector.no_board_error()
    result = calibrate(collector.views, collector.target, config)
    return CalibrationRun(result, check_calibration(result, thresholds), collector)


def run(frames: Iterable[tuple[str, np.ndarray]], target: ChessboardTarget,
        detector: DetectorConfig | None = None, config: CalibrationConfig | None = None, *,
        select: bool = False, max_views: int | None = None, thresholds: CheckThresholds | None = None,
        on_frame: Callable[[FrameOutcome, ViewCollector], None] | None = None) -> CalibrationRun:
    """Detect, select, calibrate and check. ``on_frame`` is called after every frame (progress)."""
    collector = ViewCollector(target, detector or DetectorConfig(), select=select, max_views=max_views)
    for name, image in frames:
        outcome = collector.add(name, image)
        if on_frame is not None:
            on_frame(outcome, collector)
        if collector.full and select:
            break
    return finish(collector, config, thresholds)
