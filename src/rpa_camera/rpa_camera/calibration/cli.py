"""``calibrate_camera``: calibrate a camera from chessboard views and check the set.

    calibrate_camera FOLDER|VIDEO --pattern 9x6 --square-size-m 0.025 [-o camera_info.yaml]
    calibrate_camera --topic image_raw --pattern 7x5 --square-size-m 0.028
    calibrate_camera FOLDER --charuco 10x7 --square-size-m 0.04 --marker-size-m 0.03 [--dictionary DICT_4X4_100]

A folder: every image is used (each was chosen by hand). A video, or a live image
topic: a frame is kept only when it adds coverage (ROS cameracalibrator's rule), and a
live run calibrates once the coverage is good enough (or ``--max-views`` are stored,
or on Ctrl-C with at least 3 views).

Writes ``OUT.yaml`` (camera_info, camera_calibration_parsers format), ``OUT_report.json``
and the PNGs ``OUT_coverage.png``, ``OUT_errors.png``, ``OUT_undistorted.png``.
Exit codes: 0 calibrated, 1 calibrated but ``--strict`` and warnings, 2 bad input.

``--charuco SQUARES_XxSQUARES_Y`` (a folder of images): a ChArUco board; every view may show any
part of it (:mod:`rpa_camera.calibration.charuco`). Writes the camera_info YAML and prints the
RMS and the per-view errors (no coverage report or plots for ChArUco yet).
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from rpa_common.cli import cli_main

from rpa_camera.calibration.coverage import SampleSelector, format_progress
from rpa_camera.calibration.detect import DETECTORS, DetectorConfig
from rpa_camera.calibration.pipeline import CalibrationRun, FrameOutcome, ViewCollector, finish
from rpa_camera.calibration.report import output_paths, write_outputs
from rpa_camera.calibration.solve import MODELS, CalibrationConfig
from rpa_camera.calibration.sources import is_video, iter_folder, iter_video, video_frame_count
from rpa_camera.errors import CalibrationError
from rpa_camera.target import ARUCO_DICTIONARIES, CharucoTarget, ChessboardTarget

PROG = "calibrate_camera"


def parse_pattern(text: str) -> tuple[int, int]:
    m = re.fullmatch(r"\s*(\d+)\s*[xX*,]\s*(\d+)\s*", text or "")
    if not m:
        raise CalibrationError(f"--pattern must be COLSxROWS inner corners, e.g. 9x6; got '{text}'")
    cols, rows = int(m.group(1)), int(m.group(2))
    if cols < 3 or rows < 3:
        raise CalibrationError(f"--pattern needs at least 3x3 inner corners, got {cols}x{rows}")
    return cols, rows


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit 2 (argparse adds the whole usage otherwise)
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog=PROG, description="Calibrate a camera from chessboard views (a folder of images, a video file "
        "or a live image topic), check the set, and write a camera_info YAML with a report.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Folder: all images are used. Video/topic: frames are kept when they add coverage.\n"
               "Docs: src/rpa_camera/docs/calibration.md")
    p.add_argument("source", nargs="?", help="a folder of images or a video file (omit with --topic)")
    p.add_argument("--topic", help="calibrate live from this sensor_msgs/Image topic (runs as a ROS node)")
    p.add_argument("--pattern", help="inner corners COLSxROWS, e.g. 9x6 (a 10x7-square board)")
    p.add_argument("--charuco", metavar="SXxSY", help="a ChArUco board of SXxSY squares instead of a chessboard "
                   "(folder input; needs --marker-size-m)")
    p.add_argument("--marker-size-m", type=float, default=0.0, help="ChArUco marker side in metres")
    p.add_argument("--dictionary", default="DICT_4X4_100", choices=ARUCO_DICTIONARIES,
                   help="ChArUco marker dictionary (default: %(default)s); ids from 0")
    p.add_argument("--square-size-m", type=float, required=True, help="side of one square in metres, e.g. 0.025")
    p.add_argument("-o", "--output", default="camera_info.yaml",
                   help="camera_info YAML to write; the report and PNGs go beside it (default: %(default)s)")
    p.add_argument("--camera-name", default="camera", help="camera_name in the YAML (default: %(default)s)")
    p.add_argument("--detector", choices=DETECTORS, default="classic",
                   help="classic = findChessboardCorners + cornerSubPix; sb = findChessboardCornersSB")
    fc = p.add_mutually_exclusive_group()
    fc.add_argument("--fast-check", dest="fast_check", action="store_true", default=None,
                    help="reject frames without a board quickly (CALIB_CB_FAST_CHECK; default for video and "
                         "topic). It also misses boards with squares under about 14 px")
    fc.add_argument("--no-fast-check", dest="fast_check", action="store_false",
                    help="no quick rejection (default for a folder); a frame without a board can then take seconds")
    p.add_argument("--subpix-window", type=int, default=0,
                   help="cornerSubPix half window in px; 0 = adaptive (default)")
    p.add_argument("--model", choices=MODELS, default="pinhole",
                   help="pinhole = plumb_bob (k1 k2 p1 p2 k3); fisheye = equidistant (k1..k4)")
    p.add_argument("--fix-aspect-ratio", action="store_true", help="force fx = fy")
    p.add_argument("--zero-tangent-dist", action="store_true", help="force p1 = p2 = 0")
    p.add_argument("--fix-k3", action="store_true", help="force k3 = 0 (a mild lens)")
    p.add_argument("--no-reject", action="store_true", help="keep every view (no outlier rejection)")
    p.add_argument("--reject-factor", type=float, default=3.0,
                   help="reject a view above this times the median error (default: %(default)s)")
    p.add_argument("--reject-min-px", type=float, default=1.0,
                   help="...and above this many pixels (default: %(default)s)")
    p.add_argument("--alpha", type=float, default=0.0,
                   help="P matrix: 0 = only valid pixels after rectification, 1 = all pixels (default: 0)")
    p.add_argument("--every", type=int, default=1, help="video: look at every N-th frame (default: 1)")
    p.add_argument("--max-views", type=int, default=40,
                   help="video/topic: stop after keeping this many views (default: %(default)s)")
    p.add_argument("--min-views", type=int, default=10,
                   help="topic: do not calibrate before this many views (default: %(default)s)")
    p.add_argument("--max-speed-px", type=float, default=0.0,
                   help="video/topic: refuse views whose corners moved more than this (px/frame); 0 = off")
    p.add_argument("--timeout-s", type=float, default=0.0,
                   help="topic: calibrate with what is there after this many seconds; 0 = no limit")
    p.add_argument("--no-plots", action="store_true", help="write only the YAML and the JSON report")
    p.add_argument("--strict", action="store_true", help="exit 1 when the set draws warnings")
    p.add_argument("-q", "--quiet", action="store_true", help="no per-frame progress lines")
    return p


def configs(args: argparse.Namespace, stream: bool) -> tuple[ChessboardTarget, DetectorConfig, CalibrationConfig]:
    if args.pattern is None:
        raise CalibrationError("give the board: --pattern COLSxROWS (a chessboard) or --charuco SXxSY")
    cols, rows = parse_pattern(args.pattern)
    if not args.square_size_m > 0:
        raise CalibrationError(f"--square-size-m must be > 0 (metres), got {args.square_size_m}")
    if args.square_size_m > 1.0:
        raise CalibrationError(f"--square-size-m is in metres: {args.square_size_m} m squares? (25 mm = 0.025)")
    target = ChessboardTarget(cols, rows, args.square_size_m)
    fast = stream if args.fast_check is None else args.fast_check
    detector = DetectorConfig(args.detector, fast, args.subpix_window or None)
    config = CalibrationConfig(
        model=args.model, fix_aspect_ratio=args.fix_aspect_ratio, zero_tangent_dist=args.zero_tangent_dist,
        fix_k3=args.fix_k3, reject_outliers=not args.no_reject, outlier_factor=args.reject_factor,
        outlier_min_px=args.reject_min_px, alpha=args.alpha, camera_name=args.camera_name)
    if args.every < 1 or args.max_views < 3 or args.min_views < 3:
        raise CalibrationError("--every must be >= 1, --max-views and --min-views >= 3")
    return target, detector, config


class Progress:
    """Per-frame progress lines on stdout."""

    def __init__(self, quiet: bool, total: int | None = None) -> None:
        self.quiet = quiet
        self.total = total
        self.t0 = time.monotonic()

    def frame(self, o: FrameOutcome, c: ViewCollector) -> None:
        if self.quiet:
            return
        if not c.select:
            n = f"[{c.n_frames}/{self.total}]" if self.total else f"[{c.n_frames}]"
            what = "no board" if not o.found else (
                f"board: X {o.params.x:.2f} Y {o.params.y:.2f} Size {o.params.size:.2f} Skew {o.params.skew:.2f}")
            print(f"{n} {o.name}: {what}", flush=True)
            return
        if o.kept:
            prog, good = c.progress()
            print(f"[{o.name}] kept view {len(c.views)}: {format_progress(prog)}"
                  + ("  (good enough)" if good else ""), flush=True)
        elif c.n_frames % 50 == 0:
            print(f"[{o.name}] {c.n_frames} frames read, {c.n_found} with the board, {len(c.views)} kept",
                  flush=True)


def report(run: CalibrationRun, written: dict[str, Path]) -> None:
    r = run.result
    c = r.camera
    print(f"calibrated {c.width}x{c.height} {r.config.model}: {len(r.used_views)} views "
          f"({len(r.rejected_views)} rejected), RMS {r.rms_px:.3f} px")
    print(f"  fx {c.fx:.2f}  fy {c.fy:.2f}  cx {c.cx:.2f}  cy {c.cy:.2f}  ({c.distortion_model}: "
          + ", ".join(f"{x:.5f}" for x in c.D) + ")")
    print(f"  worst view {r.worst_view.name}: {r.worst_view.error_px:.3f} px")
    skipped = run.collector.skipped
    if skipped:
        print(f"skipped {len(skipped)} unreadable file(s): " + ", ".join(n for n, _ in skipped))
    for v in r.rejected_views:
        print(f"  {v.name}: {v.note}")
    if run.warnings:
        print(f"{len(run.warnings)} warning(s) about the calibration set:")
        for w in run.warnings:
            print(f"  warning: {w}")
    else:
        print("no warnings: the set passes every check")
    for key, path in written.items():
        print(f"wrote {key}: {path}")


def calibrate_charuco_folder(args: argparse.Namespace) -> int:
    """``--charuco``: every image of the folder, any part of the board; the YAML and a summary."""
    from rpa_camera.calibration.charuco import calibrate_charuco, find_charuco_corners
    from rpa_camera.charuco import CharucoFinder

    if args.topic is not None or not Path(args.source).is_dir():
        raise CalibrationError("--charuco calibrates from a folder of images")
    if args.pattern is not None:
        raise CalibrationError("give --pattern (a chessboard) or --charuco (a ChArUco board), not both")
    sx, sy = parse_pattern(args.charuco)
    board = CharucoTarget(sx, sy, args.square_size_m, args.marker_size_m, args.dictionary)
    finder = CharucoFinder(board)
    skipped: list[tuple[str, str]] = []
    views = []
    n = 0
    for name, image in iter_folder(args.source, skipped=skipped):
        n += 1
        view = find_charuco_corners(image, board, finder)
        if not args.quiet:
            print(f"[{n}] {name}: " + ("no board" if view is None else f"{len(view.ids)} corners"), flush=True)
        if view is not None:
            views.append((name, view))
    for name, why in skipped:
        print(f"{PROG}: warning: skipped {name}: {why}", file=sys.stderr, flush=True)
    config = CalibrationConfig(fix_aspect_ratio=args.fix_aspect_ratio, zero_tangent_dist=args.zero_tangent_dist,
                               fix_k3=args.fix_k3, camera_name=args.camera_name)
    res = calibrate_charuco(views, board, config)
    c = res.camera
    path = c.save(args.output)
    print(f"calibrated {c.width}x{c.height} from {len(views)} ChArUco views of {n} images, RMS {res.rms:.3f} px")
    print(f"  fx {c.fx:.2f}  fy {c.fy:.2f}  cx {c.cx:.2f}  cy {c.cy:.2f}  (plumb_bob: "
          + ", ".join(f"{x:.5f}" for x in c.D) + ")")
    worst = int(res.view_errors_px.argmax())
    print(f"  worst view {views[worst][0]}: {res.view_errors_px[worst]:.3f} px")
    print(f"wrote camera_info: {path}")
    return 0


def calibrate_offline(args: argparse.Namespace) -> CalibrationRun:
    src = Path(args.source)
    stream = src.is_file() and is_video(src)
    if src.is_file() and not stream:
        raise CalibrationError(f"{src} is a file but not a known video type; pass a folder of images or a video")
    if not src.exists():
        raise CalibrationError(f"no such folder or video: {src}")
    target, detector, config = configs(args, stream)
    collector = ViewCollector(target, detector, select=stream,
                              selector=SampleSelector(max_speed_px=args.max_speed_px),
                              max_views=args.max_views if stream else None)
    if stream:
        total = video_frame_count(src) or None
        frames = iter_video(src, args.every)
        print(f"{PROG}: video {src} ({total or '?'} frames), keeping views that add coverage", flush=True)
    else:
        frames = iter_folder(src, skipped=collector.skipped)  # a corrupt file is left out, not fatal
        total = None
    progress = Progress(args.quiet, total)
    n = 0
    reported = 0
    for name, image in frames:
        reported = _report_skipped(collector, reported)
        outcome = collector.add(name, image)
        n += 1
        progress.frame(outcome, collector)
        if collector.full:
            print(f"{PROG}: {len(collector.views)} views kept (--max-views), stopping", flush=True)
            break
    _report_skipped(collector, reported)
    if not collector.views:
        raise collector.no_board_error()
    if not args.quiet:
        print(f"{PROG}: calibrating from {len(collector.views)} views of {n} frames ...", flush=True)
    return finish(collector, config)


def _report_skipped(collector: ViewCollector, reported: int) -> int:
    """Print the input files skipped since the last call (one line each, on stderr)."""
    for name, why in collector.skipped[reported:]:
        print(f"{PROG}: warning: skipped {name}: {why}", file=sys.stderr, flush=True)
    return len(collector.skipped)


def check_output(yaml_path: str | Path) -> None:
    """Refuse an output that cannot be written, before any work: a directory, a path under a
    file, a folder without write permission. One :class:`CalibrationError` line."""
    for key, path in output_paths(yaml_path).items():
        if path.is_dir():
            what = "-o" if key == "camera_info" else f"the {key.replace('_', ' ')} output"
            raise CalibrationError(f"{what} {path} is a directory; give a file name, "
                                   f"e.g. -o {path / 'camera_info.yaml'}")
        if path.exists() and not os.access(path, os.W_OK):
            raise CalibrationError(f"cannot write {path}: permission denied")
    parent = Path(yaml_path).parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise CalibrationError(f"cannot write {yaml_path}: {parent} is not a directory")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise CalibrationError(f"cannot write {yaml_path}: no write permission in {parent}")


def split_ros_args(argv: Sequence[str]) -> tuple[list[str], list[str]]:
    """``[... --ros-args -r __ns:=/uav1 ... [--]]`` -> (our arguments, the ROS arguments)."""
    argv = list(argv)
    if "--ros-args" not in argv:
        return argv, []
    i = argv.index("--ros-args")
    j = argv.index("--", i) if "--" in argv[i:] else len(argv)
    return argv[:i] + argv[j + 1:], argv[i:j]


def main_impl(argv: Sequence[str] | None) -> int:
    ours, ros_args = split_ros_args(argv or [])
    args = build_parser().parse_args(ours)
    args.ros_args = ros_args
    if ros_args and args.topic is None:
        raise CalibrationError("--ros-args is only for live mode (--topic)")
    if (args.source is None) == (args.topic is None):
        raise CalibrationError("give exactly one input: a folder or video file, or --topic NAME")
    check_output(args.output)  # before calibrating: a bad -o must not cost the run
    if args.charuco is not None:
        return calibrate_charuco_folder(args)
    if args.topic is not None:
        from rpa_camera.calibration.live import calibrate_live

        target, detector, config = configs(args, True)
        run = calibrate_live(args, target, detector, config)
    else:
        run = calibrate_offline(args)
    written = write_outputs(run, args.output, plots=not args.no_plots)
    report(run, written)
    return 1 if args.strict and run.warnings else 0


def main(argv: Sequence[str] | None = None) -> int:
    try:
        return cli_main(main_impl, sys.argv[1:] if argv is None else argv, PROG)
    except SystemExit as exc:  # argparse: --help (0) or a usage error (2, already printed)
        return exc.code if isinstance(exc.code, int) else 2


if __name__ == "__main__":
    raise SystemExit(main())
