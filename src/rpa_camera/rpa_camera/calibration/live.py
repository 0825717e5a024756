"""Live calibration from a ``sensor_msgs/Image`` topic: the ROS shell around the collector.

The node subscribes with sensor-data QoS (so it always sees a recent frame and never
stalls a camera), detects the board in each frame with the fast check, and keeps a view
only when it adds coverage. It stops and calibrates when the ROS coverage bars are full
(or 40 views are stored) and at least ``--min-views`` views are kept, when
``--max-views`` are kept, after ``--timeout-s``, or on Ctrl-C (with at least 3 views).
It publishes nothing. rclpy is imported only here.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from typing import Any

from rpa_camera.calibration.coverage import SampleSelector, format_progress
from rpa_camera.calibration.detect import DetectorConfig
from rpa_camera.calibration.pipeline import CalibrationRun, ViewCollector, finish
from rpa_camera.calibration.solve import HARD_MIN_VIEWS, CalibrationConfig
from rpa_camera.errors import CalibrationError, ImageCodecError
from rpa_camera.image_codec import image_to_array
from rpa_camera.target import ChessboardTarget

NODE_NAME = "calibrate_camera"


def _enough(c: ViewCollector, min_views: int) -> bool:
    _, good = c.progress()
    return c.full or (good and len(c.views) >= min_views)


def _image_handler(collector: ViewCollector, args: argparse.Namespace, state: dict, log: Any) -> Callable:
    """The subscription callback: each frame to ``collector`` until it has enough views."""

    def on_image(msg: Any) -> None:
        if state["done"]:
            return
        try:
            frame = image_to_array(msg)
            if msg.encoding in ("rgb8", "rgba8"):
                frame = frame[..., [2, 1, 0]]
            name = f"t{msg.header.stamp.sec}.{msg.header.stamp.nanosec:09d}"
            outcome = collector.add(name, frame)
        except (ImageCodecError, CalibrationError) as exc:  # a bad frame, or the camera changed mode
            state["bad"] += 1
            log.warning(f"skipping a frame ({state['bad']} so far): {exc}", key=type(exc).__name__)
            return
        if outcome.kept and not args.quiet:
            prog, good = collector.progress()
            print(f"[{collector.n_frames} frames] kept view {len(collector.views)}: {format_progress(prog)}"
                  + ("  (good enough)" if good else ""), flush=True)
        if _enough(collector, args.min_views):
            state["done"] = True

    return on_image


def _spin_until_done(node: Any, state: dict, timeout_s: float) -> bool:
    """Spin ``node`` until enough views, ``timeout_s`` (0: none) or Ctrl-C; then destroy it and shut
    rclpy down. True when interrupted."""
    import rclpy
    from rclpy.executors import ExternalShutdownException

    t0 = time.monotonic()
    try:
        while rclpy.ok() and not state["done"]:
            rclpy.spin_once(node, timeout_sec=0.1)
            if timeout_s and time.monotonic() - t0 > timeout_s:
                print(f"{NODE_NAME}: --timeout-s {timeout_s:g} reached", flush=True)
                break
    except (KeyboardInterrupt, ExternalShutdownException):
        return True
    finally:
        node.destroy_node()
        if rclpy.ok():
            rclpy.try_shutdown()
    return False


def _check_views(collector: ViewCollector, resolved: str, interrupted: bool) -> None:
    """A CalibrationError unless frames arrived and enough distinct views were kept."""
    if collector.n_frames == 0:
        raise CalibrationError(f"no image arrived on {resolved} (is the camera running? a remapping needed?)")
    if len(collector.views) < HARD_MIN_VIEWS:
        raise collector.no_board_error() if not collector.views else CalibrationError(
            f"only {len(collector.views)} distinct view(s) kept from {collector.n_frames} frames "
            f"({collector.n_found} with the board){' before Ctrl-C' if interrupted else ''}; "
            "move the board around more")


def calibrate_live(args: argparse.Namespace, target: ChessboardTarget, detector: DetectorConfig,
                   config: CalibrationConfig) -> CalibrationRun:
    import rclpy
    from rpa_common.log import SafeLog
    from rpa_common.qos import SENSOR_QOS
    from sensor_msgs.msg import Image

    collector = ViewCollector(target, detector, select=True, selector=SampleSelector(max_speed_px=args.max_speed_px),
                              max_views=args.max_views)
    state = {"done": False, "bad": 0, "error": None}
    rclpy.init(args=[NODE_NAME, *getattr(args, "ros_args", [])])
    node = rclpy.create_node(NODE_NAME)
    log = SafeLog(node.get_logger)
    topic = args.topic
    node.create_subscription(Image, topic, _image_handler(collector, args, state, log), SENSOR_QOS)
    resolved = node.resolve_topic_name(topic)
    print(f"{NODE_NAME}: listening on {resolved}; move the board through the whole frame "
          "(near and far, tilted both ways). Ctrl-C calibrates with what is there.", flush=True)
    interrupted = _spin_until_done(node, state, args.timeout_s)
    _check_views(collector, resolved, interrupted)
    print(f"{NODE_NAME}: calibrating from {len(collector.views)} views of {collector.n_frames} frames ...",
          flush=True)
    return finish(collector, config)
