"""``vps_node``: chessboard VPS. A thin ROS shell around :mod:`rpa_vps.vps`.

Subscribes (sensor-data QoS): ``camera/image_raw`` (sensor_msgs/Image), ``camera/camera_info``, and
``autopilot/imu`` (sensor_msgs/Imu: base_link in a gravity-aligned ENU world, from bridge_node)
when ``attitude_aiding`` is on. The attitude at each image's capture stamp (slerp in a short
buffer) constrains the pose's roll and pitch (:mod:`rpa_vps.vps.aiding`). Without attitude, or
with one that is stale or disagrees with the image beyond the chi-square gate, the frame falls
back to the unaided pose; ``vps/status.attitude_aiding`` says which, and diagnostics count
``aiding_<state>`` per pose. On by default: it costs nothing until an Imu arrives (the pose is
then exactly the unaided one, status "missing"), and where one does it removes the weak tilt
of a small board seen face-on (5x less vehicle error at 2.5-4 m above a level pad).

Publishes (reliable QoS, stamp = the image's capture stamp):

- ``vps/target/pose`` (PoseStamped) and ``vps/target/pose_cov`` (PoseWithCovarianceStamped):
  the TARGET frame (:mod:`rpa_camera.target`: origin at the first inner corner, z into the
  board) expressed in the camera optical frame; frame_id = the image's frame_id.
- ``vps/vehicle/pose`` and ``vps/vehicle/pose_cov``: ``base_link`` in ``map`` (the map
  frame is defined by the board, see :mod:`rpa_vps.vps.frames` and docs/vps.md); frame_id
  = ``map_frame_id``.
- ``vps/status`` (rpa_interfaces/VpsStatus): one per processed frame, detected or not.
- ``/tf_static`` (latched, as tf2's static broadcaster): base_link -> camera optical frame,
  map -> board -> target (and map -> odom when the vehicle hangs from odom); ``/tf``:
  map (or odom) -> base_link per pose; optionally ``/ap/tf``, ArduPilot's AP_DDS external
  odometry (odom -> base_link). See :mod:`rpa_vps.vps.tf` and docs/vps.md.
- ``/diagnostics``.

Covariances are 6x6 row-major in (x, y, z, rotation about fixed X, Y, Z).

Threading: the image callback only stores the newest message (a newer one replaces an
unprocessed older one, which is counted as dropped); a worker thread processes it and
publishes. The executor is never blocked and frames never queue up.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from enum import StrEnum

import numpy as np
from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped, TransformStamped
from rclpy.node import Node
from rpa_common.clock import steady_timer
from rpa_common.diagnostics import ERROR, OK, WARN, Diagnostics
from rpa_common.errors import UserError
from rpa_common.geometry import Pose
from rpa_common.log import SafeLog
from rpa_common.node_main import run_node
from rpa_common.params import Param, ParamSpec, Renamed
from rpa_common.qos import AP_TF_QOS, LATCHED_QOS, RELIABLE_QOS, SENSOR_QOS
from rpa_common.stamps import header_stamp_s
from sensor_msgs.msg import CameraInfo, Image, Imu
from tf2_msgs.msg import TFMessage

from rpa_camera.calibration.report import read_intrinsics_std
from rpa_camera.camera_model import CameraModel
from rpa_camera.errors import CameraInfoError, ImageCodecError
from rpa_camera.image_codec import image_to_array, to_gray
from rpa_camera.target import target_from_params
from rpa_camera.target_params import TARGET_PARAMETERS
from rpa_common import names
from rpa_interfaces.msg import VpsStatus
from rpa_vps.vps import (
    CovarianceModel,
    DetectorConfig,
    FrameChain,
    GateConfig,
    PipelineConfig,
    TrackState,
    VpsPipeline,
    VpsResult,
    pose_from_xyz_rpy_deg,
)
from rpa_vps.vps.aiding import AidingConfig, AidingState, AttitudeBuffer, attitude_from_imu
from rpa_vps.vps.frames import CAMERA_DOWN_RPY_DEG, target_in_board
from rpa_vps.vps.tf import (
    AP_TF_TOPIC,
    VEHICLE_PARENTS,
    FrameIds,
    Transform,
    ap_external_odom,
    static_transforms,
    vehicle_transform,
)

DESCRIPTION = ("Chessboard VPS: the target's pose in the camera frame and base_link's pose in the "
               "board-defined map frame, with covariance, from camera/image_raw + camera/camera_info.")

PARAMETERS = ParamSpec(
    Param("board_inner_cols", 7, "inner corners per chessboard row", 2, 100),
    Param("board_inner_rows", 5, "inner corners per chessboard column", 2, 100),
    Param("board_square_size_m", 0.028, "chessboard square size (m)", 1e-4, 10.0),
    *TARGET_PARAMETERS,
    Param("camera_xyz_m", [0.0, 0.0, 0.0], "camera optical frame position in base_link (m)", length=3),
    Param("camera_rpy_deg", [float(v) for v in CAMERA_DOWN_RPY_DEG], "camera optical frame orientation in "
          "base_link: roll, pitch, yaw about fixed x, y, z (deg); 180,0,-90 looks down, -90,0,-90 looks forward",
          length=3),
    Param("board_xyz_m", [0.0, 0.0, 0.0], "board frame (centre, z out of the face) in map (m)", length=3),
    Param("board_rpy_deg", [0.0, 0.0, 0.0], "board frame orientation in map (deg); 0,0,0 = lying face up, "
          "columns along map x", length=3),
    Param("map_frame_id", names.MAP_FRAME, "frame_id of the vehicle pose"),
    Param("camera_frame_id", names.CAMERA_FRAME, "frame_id of the target pose when the image has none; "
          "the camera's frame on /tf_static (set it to the camera's frame_id)"),
    Param("base_frame_id", names.BASE_FRAME, "the vehicle body frame on /tf and /tf_static"),
    Param("odom_frame_id", names.ODOM_FRAME, "the odom frame, when tf_vehicle_parent is odom"),
    Param("board_frame_id", names.BOARD_FRAME, "the board frame (centre, z out of the face) on /tf_static"),
    Param("target_frame_id", names.TARGET_FRAME, "the target frame (OpenCV's object frame) on /tf_static"),
    Param("publish_tf_static", True, "latch base_link -> camera and map -> board -> target on /tf_static"),
    Param("publish_tf", True, "broadcast the vehicle on /tf for each pose (stamp = the image's)", live=True),
    Param("tf_vehicle_parent", names.MAP_FRAME, "parent of base_link on /tf: map, or odom (REP-105; odom = map, "
          "latched as identity map -> odom)", choices=VEHICLE_PARENTS),
    Param("publish_ap_tf", False, "also publish ArduPilot's AP_DDS external odometry: odom -> base_link on "
          "/ap/tf (TFMessage, best effort, keep last 5)"),
    Param("gate_max_reprojection_px", 2.0, "reject poses whose RMS reprojection error exceeds this (px)",
          0.01, 100.0),
    Param("gate_max_jump_m", 0.15, "allowed position jump between accepted poses, plus speed * dt (m)", 0.0, 100.0),
    Param("gate_max_speed_mps", 5.0, "largest believable speed of the target relative to the camera (m/s)",
          0.0, 1000.0),
    Param("gate_max_jump_deg", 20.0, "allowed rotation jump, plus rate * dt (deg)", 0.0, 180.0),
    Param("gate_max_rate_dps", 360.0, "largest believable rotation rate (deg/s)", 0.0, 1e5),
    Param("gate_reinit_after", 5, "restart the track after this many consecutive jump-gated poses", 1, 1000),
    Param("cov_sigma_floor_px", 0.02, "floor of the corner noise used for the covariance (px)", 0.0, 100.0),
    Param("cov_noise_window", 30, "floor each frame's corner noise at the median of the last this many frames' "
          "own estimates (0 = the frame's residuals alone)", 0, 10000),
    Param("cov_inflation", 1.0, "factor on the covariance (correlated corner errors)", 1e-3, 1e6),
    Param("cov_focal_sigma_rel", 0.001, "1-sigma relative focal length uncertainty of the calibration", 0.0, 1.0),
    Param("cov_principal_sigma_px", 0.1, "1-sigma principal point uncertainty (px); also covers errors common "
          "to all corners", 0.0, 1000.0),
    Param("calibration_report", "", "calibrate_camera's OUT_report.json of the camera_info in use: the covariance "
          "takes the calibration's own fx fy cx cy 1-sigma from it (camera.std) instead of cov_focal_sigma_rel and "
          "cov_principal_sigma_px; empty = those fallbacks"),
    Param("attitude_aiding", True, "constrain roll and pitch by the autopilot's attitude (autopilot/imu) when "
          "it is fresh and consistent; off = the image alone"),
    Param("attitude_topic", names.AUTOPILOT_IMU, "sensor_msgs/Imu topic of base_link's attitude (ENU/FLU)"),
    Param("attitude_max_age_s", 0.05, "an attitude further than this from the image's capture stamp is stale (s)",
          0.0, 10.0),
    Param("attitude_default_sigma_deg", 1.0, "roll/pitch 1-sigma when the Imu's orientation covariance is all "
          "zero (unknown) (deg)", 1e-3, 90.0),
    Param("attitude_tilt_sigma_deg", 0.2, "1-sigma tilt of the chain itself, added to the attitude's: board "
          "not level, camera mounting (deg)", 0.0, 90.0),
    Param("attitude_gate_chi2", 13.8, "refuse the attitude when the image's own tilt differs from it by more "
          "than this chi-square (2 dof; 13.8 = 99.9 %)", 0.1, 1e6),
    Param("detector_search_width_px", 640, "width of the downscaled whole-frame search; 0 = off", 0, 100000),
    Param("detector_budget_px", 300000, "work budget of one frame: the most pixels the chessboard detector is "
          "given in all (ROI, guided windows, whole frame); work, not time, so any CPU finds the same boards",
          1000, 10**9),
    Renamed("detector_budget_ms", "detector_budget_px"),
    Param("detector_max_window_px", 40000, "largest window the classic chessboard detector is given (pixels): "
          "bounds the cost of one search", 1000, 10**8),
    Param("track_timeout_s", 0.5, "a track without an accepted pose for this long is lost (s)", 0.0, 3600.0),
    Param("publish_target", True, "publish vps/target/pose(_cov)", live=True),
    Param("publish_vehicle", True, "publish vps/vehicle/pose(_cov)", live=True),
    Param("publish_covariance", True, "publish the *_cov topics", live=True),
    Param("health_no_pose_warn_s", 2.0, "WARN when frames arrive but no pose was published for this long (s)",
          0.01, 3600.0, live=True),
    Param("health_no_frames_error_s", 3.0, "ERROR when no image arrived for this long (s)", 0.01, 3600.0,
          live=True),
    notes="See src/rpa_vps/docs/vps.md and config/vps_node.yaml.",
)

LATENCY_WINDOW = 300
OUTCOME_WINDOW = 30
"""Frames whose outcome (pose / no board / refused) the health status summarises."""


class Refusal(StrEnum):
    """Input the node refuses before the pipeline sees it. The value is the diagnostics counter
    and, for a refused image, VpsStatus.rejected_reason."""

    BAD_CAMERA_INFO = "bad_camera_info"
    NO_CAMERA_INFO = "no_camera_info"
    BAD_IMAGE = "bad_image"
    SIZE_MISMATCH = "size_mismatch"


class Outcome(StrEnum):
    """What became of one frame, as the health summary counts it."""

    POSE = "pose"
    NO_BOARD = "no_board"
    REJECTED = "rejected"
    """A board was seen but the pipeline refused its pose (counted as ``rejected_<Rejection>``)."""
    REFUSED = "refused"
    """The node refused the input (a :class:`Refusal`) or failed on it."""


def rejected_counter(res: VpsResult) -> str:
    """The diagnostics counter of a frame the pipeline rejected: ``rejected_<reason>``."""
    return f"rejected_{res.rejected}"


class VpsNode(Node):
    def __init__(self) -> None:
        super().__init__("vps_node")
        p = PARAMETERS.declare(self)
        self.target = target_from_params(p)
        cam_xyz, cam_rpy = p["camera_xyz_m"], p["camera_rpy_deg"]
        board_xyz, board_rpy = p["board_xyz_m"], p["board_rpy_deg"]
        self.map_frame = str(p["map_frame_id"])
        self.fallback_frame = str(p["camera_frame_id"])
        gates = GateConfig(
            max_reprojection_px=p["gate_max_reprojection_px"], max_jump_m=p["gate_max_jump_m"],
            max_speed_mps=p["gate_max_speed_mps"], max_jump_deg=p["gate_max_jump_deg"],
            max_rate_dps=p["gate_max_rate_dps"], reinit_after=p["gate_reinit_after"])
        cov = self._covariance_model(p)
        det = DetectorConfig(search_width_px=p["detector_search_width_px"], budget_px=p["detector_budget_px"],
                             max_window_px=p["detector_max_window_px"])
        timeout = p["track_timeout_s"]
        self.publish_target = bool(p["publish_target"])
        self.publish_vehicle = bool(p["publish_vehicle"])
        self.publish_cov = bool(p["publish_covariance"])
        T_cam_in_base, T_board_in_map = pose_from_xyz_rpy_deg(cam_xyz, cam_rpy), pose_from_xyz_rpy_deg(board_xyz,
                                                                                                    board_rpy)
        frames = FrameChain(self.target, T_cam_in_base, T_board_in_map)
        self.pipeline = VpsPipeline(self.target, frames, PipelineConfig(
            detector=det, gates=gates, covariance=cov, track_timeout_s=timeout, aiding=self._aiding_config(p)))
        self.attitudes = AttitudeBuffer()
        self.tf_ids = FrameIds(map=self.map_frame, odom=str(p["odom_frame_id"]), base_link=str(p["base_frame_id"]),
                               camera=self.fallback_frame, board=str(p["board_frame_id"]),
                               target=str(p["target_frame_id"]))
        try:
            self.tf_ids.check()
        except ValueError as exc:
            raise UserError(f"vps_node: {exc}") from None
        self.tf_parent = str(p["tf_vehicle_parent"])
        self.publish_tf = bool(p["publish_tf"])

        self.log = SafeLog(self.get_logger)
        self.diag = Diagnostics(self, "vps")
        self._set_health(p["health_no_frames_error_s"], p["health_no_pose_warn_s"])
        PARAMETERS.watch(self, self._on_parameters)
        self._outcomes: deque[str] = deque(maxlen=OUTCOME_WINDOW)
        self.pub_target = self.create_publisher(PoseStamped, names.VPS_TARGET_POSE, RELIABLE_QOS)
        self.pub_target_cov = self.create_publisher(PoseWithCovarianceStamped, names.VPS_TARGET_POSE_COV,
                                                    RELIABLE_QOS)
        self.pub_vehicle = self.create_publisher(PoseStamped, names.VPS_VEHICLE_POSE, RELIABLE_QOS)
        self.pub_vehicle_cov = self.create_publisher(PoseWithCovarianceStamped, names.VPS_VEHICLE_POSE_COV,
                                                     RELIABLE_QOS)
        self.pub_status = self.create_publisher(VpsStatus, names.VPS_STATUS, RELIABLE_QOS)
        # TF topics are absolute, as tf2's broadcasters make them (a namespaced bring-up remaps them).
        self.pub_tf = self.create_publisher(TFMessage, names.TF, RELIABLE_QOS)
        self.pub_ap_tf = self.create_publisher(TFMessage, AP_TF_TOPIC, AP_TF_QOS) if p["publish_ap_tf"] else None
        self.pub_tf_static = None
        if p["publish_tf_static"]:
            self.pub_tf_static = self.create_publisher(TFMessage, names.TF_STATIC, LATCHED_QOS)
            self.pub_tf_static.publish(tf_message(static_transforms(
                self.tf_ids, T_cam_in_base, T_board_in_map, target_in_board(self.target), self.tf_parent),
                self.get_clock().now().to_msg()))

        self.camera: CameraModel | None = None
        self._info_key: tuple | None = None
        self._lock = threading.Condition()
        self._pending: tuple[Image, float] | None = None
        self._running = True
        self._latencies: deque[float] = deque(maxlen=LATENCY_WINDOW)
        self._proc_ms: deque[float] = deque(maxlen=LATENCY_WINDOW)
        self.create_subscription(CameraInfo, names.CAMERA_INFO, self._on_info, SENSOR_QOS)
        self.create_subscription(Image, names.CAMERA_IMAGE, self._on_image, SENSOR_QOS)
        if self.aiding:
            self.create_subscription(Imu, str(p["attitude_topic"]), self._on_imu, SENSOR_QOS)
        steady_timer(self, 1.0, self._update_diagnostics)
        self._worker = threading.Thread(target=self._work, name="vps_worker", daemon=True)
        self._worker.start()
        self.diag.status(WARN, "waiting for camera_info and images")
        self.log.info(
            f"vps_node: {self.target.description}; "
            f"camera in base_link xyz={cam_xyz} rpy_deg={cam_rpy}; board in {self.map_frame} "
            f"xyz={board_xyz} rpy_deg={board_rpy}; {self.calibration_sigma_text}", throttle=False)

    def _covariance_model(self, p: dict) -> CovarianceModel:
        """The covariance settings; the calibration's 1-sigma from ``calibration_report`` when one is named
        (a bad one is a startup error: silently falling back would misstate the covariance)."""
        sigma = None
        if p["calibration_report"]:
            try:
                sigma = read_intrinsics_std(p["calibration_report"])
            except ValueError as exc:
                raise UserError(f"vps_node: calibration_report: {exc}") from None
            self.calibration_sigma_text = ("calibration 1-sigma fx fy cx cy " + ", ".join(f"{x:.3g}" for x in sigma)
                                           + f" px from {p['calibration_report']}")
        else:
            self.calibration_sigma_text = (f"calibration 1-sigma: the fallback, focal {p['cov_focal_sigma_rel']:g} "
                                           f"relative, principal point {p['cov_principal_sigma_px']:g} px")
        return CovarianceModel(
            sigma_floor_px=p["cov_sigma_floor_px"], inflation=p["cov_inflation"],
            focal_sigma_rel=p["cov_focal_sigma_rel"], principal_sigma_px=p["cov_principal_sigma_px"],
            intrinsics_sigma_px=sigma, noise_window=p["cov_noise_window"])

    def _aiding_config(self, p: dict) -> AidingConfig:
        self.aiding = bool(p["attitude_aiding"])
        self._aiding_warned: set[str] = set()  # the fallback states warned about once already
        self.attitude_max_age_s = float(p["attitude_max_age_s"])
        self.attitude_default_sigma = math.radians(p["attitude_default_sigma_deg"])
        return AidingConfig(enabled=self.aiding, max_age_s=self.attitude_max_age_s, gate_chi2=p["attitude_gate_chi2"],
                            tilt_sigma_rad=math.radians(p["attitude_tilt_sigma_deg"]))

    # ---- live parameters (checked by PARAMETERS.watch) ------------------------------------------
    def _set_health(self, no_frames_error_s: float, no_pose_warn_s: float) -> None:
        self.no_frames_error_s, self.no_pose_warn_s = float(no_frames_error_s), float(no_pose_warn_s)
        self.diag.expect_flow("frames_received", self.no_frames_error_s, "images", level=ERROR)
        self.diag.expect_flow("poses_published", self.no_pose_warn_s, "poses", level=WARN)

    def _on_parameters(self, changes: dict) -> None:
        self.publish_target = bool(changes.get("publish_target", self.publish_target))
        self.publish_vehicle = bool(changes.get("publish_vehicle", self.publish_vehicle))
        self.publish_cov = bool(changes.get("publish_covariance", self.publish_cov))
        self.publish_tf = bool(changes.get("publish_tf", self.publish_tf))
        if {"health_no_frames_error_s", "health_no_pose_warn_s"} & changes.keys():
            self._set_health(changes.get("health_no_frames_error_s", self.no_frames_error_s),
                             changes.get("health_no_pose_warn_s", self.no_pose_warn_s))
        self.log.info("parameters: " + ", ".join(f"{k}={v}" for k, v in changes.items()), throttle=False)

    # ---- callbacks (executor thread: cheap, never blocking) --------------------------------
    def _on_info(self, msg: CameraInfo) -> None:
        key = (msg.width, msg.height, tuple(msg.k), tuple(msg.d), msg.distortion_model)
        if key == self._info_key:
            return
        try:
            model = CameraModel.from_msg(msg)
        except (CameraInfoError, ValueError) as exc:
            self._refuse(Refusal.BAD_CAMERA_INFO, f"camera_info refused (keeping the last good one): {exc}")
            return
        self._info_key = key
        self.camera = model
        self.log.info(f"camera_info: {model.width}x{model.height} fx={model.fx:.1f} fy={model.fy:.1f} "
                      f"{model.distortion_model} D={np.round(model.D, 4).tolist()}", throttle=False)

    def _on_imu(self, msg: Imu) -> None:
        o = msg.orientation
        try:
            att = attitude_from_imu(header_stamp_s(msg), (o.x, o.y, o.z, o.w), msg.orientation_covariance,
                                    self.attitude_default_sigma)
        except ValueError as exc:
            self.diag.error("bad_attitude", f"attitude refused: {exc}")
            self.log.warning(f"attitude refused: {exc}", key="bad_attitude")
            return
        if att is None:  # the Imu says it has no orientation
            self.diag.count("attitude_without_orientation")
            return
        with self._lock:
            self.attitudes.add(att)
        self.diag.count("attitudes_received")

    def _on_image(self, msg: Image) -> None:
        now = self._now_s()
        with self._lock:
            if self._pending is not None:
                self.diag.count("frames_dropped_stale")
            self._pending = (msg, now)
            self._lock.notify()
        self.diag.count("frames_received")

    # ---- worker ---------------------------------------------------------------------------------
    def _work(self) -> None:
        while True:
            with self._lock:
                while self._pending is None and self._running:
                    self._lock.wait(0.5)
                if not self._running:
                    return
                msg, t_recv = self._pending
                self._pending = None
            try:
                self._process(msg, t_recv)
            except Exception as exc:  # a bug must not kill the worker; count and say it
                self.diag.error("internal_error", f"{type(exc).__name__}: {exc}")
                self._outcomes.append(Outcome.REFUSED)
                self.log.error(f"frame processing failed: {type(exc).__name__}: {exc}", key="internal_error")

    def _process(self, msg: Image, t_recv: float) -> None:
        camera = self.camera
        if camera is None:
            self._refuse(Refusal.NO_CAMERA_INFO, "no valid camera_info received yet; frame skipped", msg, t_recv)
            return
        try:
            gray = to_gray(image_to_array(msg), msg.encoding)
        except ImageCodecError as exc:
            self._refuse(Refusal.BAD_IMAGE, f"image refused: {exc}", msg, t_recv)
            return
        if gray.shape != (camera.height, camera.width):
            self._refuse(Refusal.SIZE_MISMATCH, f"image is {gray.shape[1]}x{gray.shape[0]} but camera_info is "
                                          f"{camera.width}x{camera.height}; frame skipped", msg, t_recv)
            return
        stamp = header_stamp_s(msg)
        attitude = None
        if self.aiding:
            with self._lock:
                attitude = self.attitudes.at(stamp, self.attitude_max_age_s)
        res = self.pipeline.process(gray, camera, stamp, attitude=attitude)
        latency = (self._now_s() - t_recv) * 1e3
        self._latencies.append(latency)
        self._proc_ms.append(res.timing_ms.get("total", math.nan))
        self.diag.count("frames_processed")
        if res.detected:
            self.diag.count("poses_published")
            self.diag.count(f"aiding_{res.aiding}")
            if res.aiding not in (AidingState.AIDED, AidingState.OFF):
                # WARN the first time per state (e.g. no bridge running), then DEBUG: the count is in diagnostics
                line = (f"attitude aiding: {res.aiding}{': ' + res.aiding_detail if res.aiding_detail else ''}; "
                        "unaided pose")
                if res.aiding not in self._aiding_warned:
                    self._aiding_warned.add(res.aiding)
                    self.log.warning(f"{line} (further ones at DEBUG, counted in diagnostics aiding_{res.aiding})",
                                     throttle=False)
                else:
                    self.log.debug(line, key=f"aiding_{res.aiding}")
            self._outcomes.append(Outcome.POSE)
        elif res.rejected is not None:
            self.diag.count(rejected_counter(res))
            self._outcomes.append(Outcome.REJECTED)
        else:
            self._outcomes.append(Outcome.NO_BOARD)
        # Status first: the bridge takes a pose's reset_counter from the status with its stamp.
        self._publish_status(msg, res, latency)
        self._publish(msg, res)

    def _now_s(self) -> float:
        """A steady clock, for latencies (receipt to publication): on simulated time the node's clock
        moves in /clock ticks and would read 0 ms. Image stamps are never compared with any clock,
        so a camera on simulated time loses nothing to staleness."""
        return time.monotonic()

    def _refuse(self, key: Refusal, message: str, msg: Image | None = None, t_recv: float | None = None) -> None:
        """Count and log (throttled per kind) a refused input; a refused image still gets its vps/status."""
        self.diag.error(key, message)
        self.log.warning(message, key=key)
        if msg is None:
            return
        self._outcomes.append(Outcome.REFUSED)
        res = VpsResult(stamp_s=0.0, track_state=self.pipeline.state, reset_counter=self.pipeline.reset_counter,
                        rejected=key)
        latency = (self._now_s() - t_recv) * 1e3 if t_recv is not None else math.nan
        self._publish_status(msg, res, latency)

    # ---- publishing ----------------------------------------------------------------------------
    def _publish(self, msg: Image, res: VpsResult) -> None:
        if not res.detected:
            return
        frame_id = msg.header.frame_id or self.fallback_frame
        if self.publish_target:
            self.pub_target.publish(pose_stamped(res.target_in_cam, msg.header.stamp, frame_id))
            if self.publish_cov:
                self.pub_target_cov.publish(pose_cov_stamped(res.target_in_cam, res.target_cov,
                                                             msg.header.stamp, frame_id))
        if self.publish_vehicle:
            self.pub_vehicle.publish(pose_stamped(res.vehicle_in_map, msg.header.stamp, self.map_frame))
            if self.publish_cov:
                self.pub_vehicle_cov.publish(pose_cov_stamped(res.vehicle_in_map, res.vehicle_cov,
                                                              msg.header.stamp, self.map_frame))
        if self.publish_tf:
            self.pub_tf.publish(tf_message([vehicle_transform(self.tf_ids, res.vehicle_in_map, self.tf_parent)],
                                           msg.header.stamp))
        if self.pub_ap_tf is not None:
            self.pub_ap_tf.publish(tf_message([ap_external_odom(res.vehicle_in_map)], msg.header.stamp))
        if self.pub_tf_static is not None and frame_id != self.tf_ids.camera:
            self.diag.count("tf_camera_frame_mismatch")
            self.log.warning(f"images are in frame {frame_id!r} but /tf_static places {self.tf_ids.camera!r} "
                             "(camera_frame_id): the target pose is not connected to the TF tree",
                             key="tf_camera_frame")

    def _publish_status(self, msg: Image, res: VpsResult, latency_ms: float) -> None:
        st = VpsStatus()
        st.header.stamp = msg.header.stamp
        st.header.frame_id = msg.header.frame_id or self.fallback_frame
        st.detected = bool(res.detected)
        st.track_state = str(res.track_state)
        st.reset_counter = int(res.reset_counter) % 256
        st.reprojection_error_px = float(res.reprojection_error_px) if res.detected else math.nan
        st.latency_ms = float(latency_ms)
        st.detector_path = str(res.detector_path or "")
        st.rejected_reason = res.rejected_reason
        st.attitude_aiding = str(res.aiding) if res.detected else ""
        self.pub_status.publish(st)

    def _update_diagnostics(self) -> None:
        d = self.diag
        d.set("track_state", str(self.pipeline.state))
        d.set("reset_counter", self.pipeline.reset_counter)
        d.set("attitude_aiding", "on" if self.aiding else "off")
        if self._latencies:
            lat = np.asarray(self._latencies)
            d.set("latency_median_ms", float(np.median(lat)))
            d.set("latency_p95_ms", float(np.percentile(lat, 95)))
            d.set("processing_median_ms", float(np.nanmedian(np.asarray(self._proc_ms))))
        recent = list(self._outcomes)
        summary = ", ".join(f"{k} {recent.count(k)}" for k in Outcome if recent.count(k))
        d.set("recent_frames", summary or "none")
        if self.camera is None:
            d.status(ERROR if d.counters.get("frames_received", 0) else WARN, "no valid camera_info")
        elif not recent:
            d.status(WARN, "no frames processed yet")
        elif Outcome.POSE not in recent:
            why = f"; last refusal: {d.last_error}" if Outcome.REFUSED in recent and d.last_error else ""
            d.status(WARN, f"no pose in the last {len(recent)} frames ({summary}){why}")
        elif self.pipeline.state == TrackState.ACQUIRED:
            d.status(OK, f"target tracked ({summary} of the last {len(recent)} frames)")
        else:
            d.status(WARN, f"target lost ({summary} of the last {len(recent)} frames)")

    def close(self) -> None:
        with self._lock:
            self._running = False
            self._lock.notify()
        self._worker.join(2.0)


# ---- message conversion -------------------------------------------------------------------------
def pose_stamped(pose: Pose, stamp, frame_id: str) -> PoseStamped:
    m = PoseStamped()
    m.header.stamp = stamp
    m.header.frame_id = frame_id
    _fill_pose(m.pose, pose)
    return m


def pose_cov_stamped(pose: Pose, cov: np.ndarray, stamp, frame_id: str) -> PoseWithCovarianceStamped:
    m = PoseWithCovarianceStamped()
    m.header.stamp = stamp
    m.header.frame_id = frame_id
    _fill_pose(m.pose.pose, pose)
    m.pose.covariance = [float(v) for v in np.asarray(cov, dtype=np.float64).reshape(36)]
    return m


def transform_stamped(tr: Transform, stamp) -> TransformStamped:
    m = TransformStamped()
    m.header.stamp = stamp
    m.header.frame_id = tr.parent
    m.child_frame_id = tr.child
    m.transform.translation.x, m.transform.translation.y, m.transform.translation.z = (float(v) for v in tr.pose.t)
    r = m.transform.rotation
    r.x, r.y, r.z, r.w = (float(v) for v in tr.pose.to_quaternion())
    return m


def tf_message(transforms: list[Transform], stamp) -> TFMessage:
    return TFMessage(transforms=[transform_stamped(tr, stamp) for tr in transforms])


def _fill_pose(p, pose: Pose) -> None:
    p.position.x, p.position.y, p.position.z = (float(v) for v in pose.t)
    q = pose.to_quaternion()
    p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w = (float(v) for v in q)


def main(argv=None) -> int:
    return run_node(VpsNode, DESCRIPTION, argv, PARAMETERS.help())


if __name__ == "__main__":
    raise SystemExit(main())
