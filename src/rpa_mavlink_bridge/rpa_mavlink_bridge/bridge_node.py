"""bridge_node: VPS poses in, VISION_POSITION_ESTIMATE out, autopilot feedback back on ROS.

Subscribes (relative names, RELIABLE_QOS):
  vps/vehicle/pose_cov  geometry_msgs/PoseWithCovarianceStamped  (input_type "pose_cov", the default)
  vps/vehicle/pose      geometry_msgs/PoseStamped                (input_type "pose")
  vps/status            rpa_interfaces/VpsStatus                 (reset_counter; parameter status_topic)
                        A pose waits (at most status_wait_s) for the status of its own stamp,
                        so it carries that frame's reset_counter whichever arrives first.
Publishes:
  autopilot/state           rpa_interfaces/AutopilotState        (each heartbeat and link-state change;
                            "connected" only ever with the heartbeat's content)
  autopilot/ekf_status      rpa_interfaces/AutopilotEkfStatus    (EKF_STATUS_REPORT)
  autopilot/local_position  rpa_interfaces/AutopilotLocalPosition (LOCAL_POSITION_NED, converted to ENU)
  autopilot/statustext      rpa_interfaces/AutopilotStatusText   (STATUSTEXT)
  autopilot/imu             sensor_msgs/Imu                      (ATTITUDE_QUATERNION, requested at
                            attitude_rate_hz: FLU body in ENU, FLU rates, stamped on ROS time through
                            TIMESYNC; no linear acceleration: its covariance[0] is -1)
Sends, besides VISION_POSITION_ESTIMATE: TIMESYNC (every timesync_period_s, and answers to the
autopilot's), and with landing_target:=true one LANDING_TARGET per target pose (landing_target_topic,
geometry_msgs/PoseStamped, the target in the camera frame) for ArduPilot precision landing.
  /diagnostics              rates, drops by reason, link state, reset-counter source

The node only translates: decisions are :class:`~rpa_mavlink_bridge.bridge.VisionBridge`'s,
MAVLink I/O is :class:`~rpa_mavlink_bridge.link.MavlinkLink`'s background thread, so no
callback ever waits on the link. Staleness is judged on the node clock, which follows
/clock under ``use_sim_time:=true``; the node's own timers run on the steady clock.
Every log line goes through :class:`rpa_common.log.SafeLog` (throttled per drop reason,
per link-error kind), and no callback lets an exception reach the executor.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence

import numpy as np
from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from rclpy.node import Node
from rpa_common.clock import steady_timer
from rpa_common.diagnostics import ERROR, OK, WARN, Diagnostics
from rpa_common.errors import UserError
from rpa_common.log import SafeLog
from rpa_common.node_main import run_node
from rpa_common.params import Param, ParamSpec
from rpa_common.qos import LATCHED_QOS, RELIABLE_QOS
from rpa_common.rotations import CAMERA_DOWN_RPY_DEG, matrix_from_quaternion
from rpa_common.stamps import header_stamp_ns
from sensor_msgs.msg import Imu
from std_msgs.msg import Header
from tf2_msgs.msg import TFMessage

from rpa_common import names
from rpa_interfaces.msg import (
    AutopilotEkfStatus,
    AutopilotLocalPosition,
    AutopilotState,
    AutopilotStatusText,
    VpsStatus,
)
from rpa_mavlink_bridge import conversions, messages
from rpa_mavlink_bridge.attitude import AttitudeStream, ImuSample, TimeSync, imu_covariances, imu_from_attitude
from rpa_mavlink_bridge.bridge import (
    COVARIANCE_SOURCES,
    EXPECTED_DROPS,
    BridgeConfig,
    Origin,
    OriginAnnouncer,
    PoseSample,
    StatusPairing,
    VisionBridge,
)
from rpa_mavlink_bridge.endpoint import exposure_warning
from rpa_mavlink_bridge.feeders import Publisher, PublisherGate, fully_qualified, gid_hex
from rpa_mavlink_bridge.landing import LandingTargetConfig, LandingTargetSender
from rpa_mavlink_bridge.link import MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY, LinkConfig, LinkState, MavlinkLink
from rpa_mavlink_bridge.signing import load_signing_key, state_file_for

CLOCK_STEP_HEALTH_S = 10.0  # how long health reports a backward step of the ROS clock
DEFAULT_TOPICS = {"pose_cov": names.VPS_VEHICLE_POSE_COV, "pose": names.VPS_VEHICLE_POSE}

PARAMETERS = ParamSpec(
    Param("input_type", "pose_cov", "input message type: pose_cov (PoseWithCovarianceStamped) or pose "
          "(PoseStamped)", choices=("pose_cov", "pose")),
    Param("pose_topic", "", "input topic; empty = vps/vehicle/pose_cov or vps/vehicle/pose by input_type"),
    Param("status_topic", names.VPS_STATUS, "rpa_interfaces/VpsStatus topic giving reset_counter; empty = none"),
    Param("status_wait_s", 0.1, "hold a pose at most this long for the VpsStatus of its stamp (its reset_counter); "
          "0 = never wait", 0.0, 1.0),
    Param("url", "udpin:127.0.0.1:14550", "link: udpout:HOST:PORT, udpin:HOST:PORT, tcp:HOST:PORT or /dev/ttyAMA0"),
    Param("baud", 921600, "serial baud rate (ArduPilot SERIALn_BAUD 921 = 921600)", 1200, 4000000),
    Param("system_id", 1, "our MAVLink system id (usually the vehicle's own, 1)", 1, 255),
    Param("component_id", MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY, "our MAVLink component id (197 = "
          "VISUAL_INERTIAL_ODOMETRY)", 1, 255),
    Param("autopilot_system_id", 0, "system id of the autopilot to follow; 0 = the first one heard", 0, 255),
    Param("autopilot_component_id", 0, "component id of the autopilot to follow (1 = AUTOPILOT1); 0 = the first "
          "one heard", 0, 255),
    Param("heartbeat_rate_hz", 1.0, "HEARTBEAT rate", 0.1, 10.0),
    Param("autopilot_timeout_s", 3.0, "autopilot counts as lost after this long without its heartbeat (then "
          "reconnect)", 0.5, 60.0),
    Param("reconnect_period_s", 1.0, "first wait before re-opening the link after an error (then doubling)",
          0.01, 60.0),
    Param("reconnect_max_period_s", 5.0, "longest wait between attempts to re-open the link", 0.01, 600.0),
    Param("signing_key_file", "", "MAVLink 2 signing key file (32 bytes, 64 hex digits or a passphrase); empty = "
          "off"),
    Param("pose_publisher_node", "", "accept poses only while this node (e.g. vps_node, relative to our namespace) "
          "is the pose topic's one publisher; empty = from any publisher"),
    Param("require_autopilot", True, "send poses only while an autopilot heartbeat is current"),
    Param("rate_cap_hz", 30.0, "maximum VISION_POSITION_ESTIMATE rate (ArduPilot needs >= 4 Hz, fuses <= 50 Hz)",
          1.0, 100.0),
    Param("pose_timeout_s", 0.3, "poses older than this (header stamp vs node clock) are dropped, never sent",
          0.01, 5.0),
    Param("max_future_stamp_s", 1.0, "a VpsStatus stamped more than this ahead of the node clock is dropped "
          "(status_future_stamp), never a pairing reference; poses: the lesser of this and pose_timeout_s",
          0.01, 60.0),
    Param("expected_frame_id", names.MAP_FRAME, "frame_id a pose must have; empty = accept any"),
    Param("covariance_source", "message", "message (fallback: configured), configured, or unknown (NaN)",
          choices=COVARIANCE_SOURCES),
    Param("position_noise_m", 0.05, "1-sigma position noise used when the message has no usable covariance",
          1e-4, 100.0),
    Param("roll_pitch_noise_deg", 2.0, "1-sigma roll/pitch noise used when the message has none", 0.01, 90.0),
    Param("yaw_noise_deg", 3.0, "1-sigma yaw noise used when the message has none", 0.01, 180.0),
    Param("send_speed", False, "also send VISION_SPEED_ESTIMATE from successive poses"),
    Param("set_origin", False, "send SET_GPS_GLOBAL_ORIGIN and SET_HOME_POSITION once the autopilot is seen"),
    Param("origin_latitude_deg", 0.0, "EKF origin latitude (WGS84)", -90.0, 90.0),
    Param("origin_longitude_deg", 0.0, "EKF origin longitude (WGS84)", -180.0, 180.0),
    Param("origin_altitude_m", 0.0, "EKF origin altitude (AMSL)", -1000.0, 10000.0),
    Param("origin_retry_period_s", 5.0, "repeat the origin until GPS_GLOBAL_ORIGIN comes back, this often",
          0.1, 600.0),
    Param("origin_max_attempts", 10, "give up repeating the origin after this many sends", 1, 1000),
    Param("local_position_rate_hz", 5.0, "request LOCAL_POSITION_NED at this rate; 0 = do not request", 0.0, 50.0),
    Param("ekf_status_rate_hz", 2.0, "request EKF_STATUS_REPORT at this rate; 0 = do not request", 0.0, 50.0),
    Param("autopilot_frame_id", names.MAP_FRAME, "frame_id of autopilot/local_position (ENU)"),
    Param("attitude_rate_hz", 50.0, "request ATTITUDE_QUATERNION at this rate and publish it on autopilot/imu; "
          "0 = do not request", 0.0, 400.0),
    Param("attitude_frame_id", names.BASE_FRAME, "frame_id of autopilot/imu (the FLU body)"),
    Param("attitude_stddev_deg", 0.5, "1-sigma attitude error of the autopilot, each axis (orientation "
          "covariance of autopilot/imu)", 1e-4, 90.0),
    Param("gyro_stddev_dps", 0.5, "1-sigma body-rate error, each axis (angular velocity covariance)", 1e-4, 1000.0),
    Param("timesync_period_s", 1.0, "send TIMESYNC this often to map the autopilot's boot time onto ROS time; "
          "0 = off (stamps: arrival minus attitude_link_delay_s)", 0.0, 60.0),
    Param("attitude_link_delay_s", 0.003, "one-way link delay assumed until TIMESYNC has answered (or without it)",
          0.0, 1.0),
    Param("landing_target", False, "send LANDING_TARGET (ArduPilot PLND_TYPE 1) for each target pose"),
    Param("landing_target_topic", names.VPS_TARGET_POSE, "geometry_msgs/PoseStamped: the target in the camera "
          "optical frame"),
    Param("landing_target_id", 0, "LANDING_TARGET target_num", 0, 255),
    Param("landing_target_max_age_s", 0.2, "target poses older than this (stamp vs node clock) are not sent",
          0.01, 5.0),
    Param("landing_target_aim_m", [0.0, 0.0, 0.0], "the aim point in the target frame (m); [0, 0, 0], the default: "
          "the pad's centre, read from /tf_static (landing_target_board_frame_id -> landing_target_frame_id, which "
          "vps_node latches), for either target type", length=3),
    Param("landing_target_board_frame_id", names.BOARD_FRAME, "the board frame (the pad's centre) on /tf_static, "
          "as vps_node's board_frame_id"),
    Param("landing_target_frame_id", names.TARGET_FRAME, "the target frame of landing_target_topic's poses on "
          "/tf_static, as vps_node's target_frame_id"),
    Param("landing_target_size_m", [0.0, 0.0], "the pad's size along image x and y (m), for size_x / size_y; "
          "0 = not sent", length=2),
    Param("landing_target_position", True, "send the position form too (x, y, z, q, position_valid 1, "
          "MAV_FRAME_BODY_FRD); ArduPilot then uses it instead of the angles"),
    Param("camera_rpy_deg", [float(v) for v in CAMERA_DOWN_RPY_DEG], "camera optical frame orientation in "
          "base_link (deg, as vps_node's): rotates the landing target into body FRD", length=3),
)


class BridgeNode(Node):
    def __init__(self) -> None:
        super().__init__("mavlink_bridge")
        self.log = SafeLog(self.get_logger)
        p = PARAMETERS.declare(self)
        self.p = p
        try:
            self.bridge = VisionBridge(BridgeConfig(
                rate_cap_hz=p["rate_cap_hz"], pose_timeout_s=p["pose_timeout_s"], max_future_s=p["max_future_stamp_s"],
                expected_frame_id=p["expected_frame_id"], covariance_source=p["covariance_source"],
                position_noise_m=p["position_noise_m"], roll_pitch_noise_rad=math.radians(p["roll_pitch_noise_deg"]),
                yaw_noise_rad=math.radians(p["yaw_noise_deg"]), send_speed=p["send_speed"],
                require_autopilot=p["require_autopilot"]))
            self.origin = Origin(p["origin_latitude_deg"], p["origin_longitude_deg"], p["origin_altitude_m"]) \
                if p["set_origin"] else None
        except ValueError as exc:
            raise UserError(str(exc)) from None
        if p["status_wait_s"] >= p["pose_timeout_s"]:
            raise UserError(f"parameter 'status_wait_s' is {p['status_wait_s']}; it must be below pose_timeout_s "
                            f"({p['pose_timeout_s']}), or every held pose would go stale")
        if p["rate_cap_hz"] < 4.0:
            self.log.warning(f"rate_cap_hz {p['rate_cap_hz']} is below the 4 Hz ArduPilot needs", throttle=False)
        key = load_signing_key(p["signing_key_file"]) if p["signing_key_file"] else None
        self.link = self._make_link(p, key)
        self.url = str(self.link.endpoint)
        self._setup_attitude_and_landing(p)
        self.announcer = OriginAnnouncer(p["origin_retry_period_s"], p["origin_max_attempts"])
        self.statustext = messages.StatusTextAssembler()
        self.pairing = StatusPairing(p["status_wait_s"], self.bridge.reset)
        self._status_publishers = 0
        self._generation = 0
        self._hb_generation = -1
        self._link_state = LinkState.CLOSED
        self._heartbeat: messages.HeartbeatInfo | None = None
        self._link_errors: dict[str, int] = {}
        self._logged_error_kinds: set[str] = set()  # logged once each per outage
        self._callback_s: list[float] = []
        self._held_s: list[float] = []
        self._clock_step_mono = -math.inf  # when the ROS clock last stepped back (health says so for a while)

        self.diag = Diagnostics(self, "mavlink bridge", hardware_id=self.url)
        self.diag.set("url", self.url)
        self.diag.set("input_type", p["input_type"])
        self.diag.set("signing", "on" if key else "off")
        # "connected" alone is not health: the autopilot's heartbeats and the poses must keep coming.
        self.diag.expect_flow("link_autopilot_heartbeats", p["autopilot_timeout_s"], "autopilot heartbeats", ERROR)
        # WARN while none has been sent yet; once poses have flowed, a stop of 5 x pose_timeout_s (1.5 s) is
        # ERROR: the autopilot is dead-reckoning without vision
        self.diag.expect_flow("sent", max(1.0, p["pose_timeout_s"]), "poses sent", WARN,
                              error_after_s=max(1.5, 5 * p["pose_timeout_s"]))
        if p["attitude_rate_hz"] > 0:
            self.diag.expect_flow("attitude_received", self.attitude.stall_s, "autopilot attitude", ERROR)
        self.pub_imu = self.create_publisher(Imu, names.AUTOPILOT_IMU, RELIABLE_QOS)
        self.pub_state = self.create_publisher(AutopilotState, names.AUTOPILOT_STATE, RELIABLE_QOS)
        self.pub_ekf = self.create_publisher(AutopilotEkfStatus, names.AUTOPILOT_EKF_STATUS, RELIABLE_QOS)
        self.pub_local = self.create_publisher(AutopilotLocalPosition, names.AUTOPILOT_LOCAL_POSITION, RELIABLE_QOS)
        self.pub_text = self.create_publisher(AutopilotStatusText, names.AUTOPILOT_STATUSTEXT, RELIABLE_QOS)
        topic = p["pose_topic"] or DEFAULT_TOPICS[p["input_type"]]
        msg_type = PoseWithCovarianceStamped if p["input_type"] == "pose_cov" else PoseStamped
        self.gate = PublisherGate(topic, fully_qualified(p["pose_publisher_node"], self.get_namespace()),
                                  lambda: self._pose_publishers(topic), lambda: self.count_publishers(topic))
        self.create_subscription(msg_type, topic, self._guard(self._on_pose), RELIABLE_QOS)
        if p["status_topic"]:
            self.create_subscription(VpsStatus, p["status_topic"], self._guard(self._on_status), RELIABLE_QOS)
        # the link and the holds run on real time, /clock or not
        steady_timer(self, 0.05, self._guard(self._poll))
        if p["timesync_period_s"] > 0:
            steady_timer(self, p["timesync_period_s"], self._guard(self._send_timesync))
        if self.landing is not None:
            self.create_subscription(PoseStamped, p["landing_target_topic"], self._guard(self._on_target_pose),
                                     RELIABLE_QOS)
            if self.landing.config.aim_m is None:  # aim at the centre: learn it from /tf_static
                self.create_subscription(TFMessage, names.TF_STATIC, self._guard(self._on_tf_static), LATCHED_QOS)
        steady_timer(self, 1.0, self._guard(self._update_diagnostics))
        self._hold_timer = steady_timer(self, 0.01, self._guard(self._release_held), autostart=False)
        self._start_link()
        self.log.info(
            f"bridging {topic} ({msg_type.__name__}) -> VISION_POSITION_ESTIMATE on {self.url} as "
            f"{p['system_id']}/{p['component_id']}, cap {p['rate_cap_hz']:g} Hz, signing {'on' if key else 'off'}",
            throttle=False)

    def close(self) -> None:
        self.link.close()

    def _make_link(self, p: dict, key: bytes | None) -> MavlinkLink:
        # The link thread wakes the executor for each message (the attitude is stamped at its arrival
        # and published at once); the 50 ms poll drains too, should a wake-up be missed.
        self._rx_wake = self.create_guard_condition(self._guard(self._drain))
        link = MavlinkLink(LinkConfig(
            url=p["url"], baud=p["baud"], system_id=p["system_id"], component_id=p["component_id"],
            heartbeat_rate_hz=p["heartbeat_rate_hz"], autopilot_timeout_s=p["autopilot_timeout_s"],
            reconnect_period_s=p["reconnect_period_s"], reconnect_max_period_s=p["reconnect_max_period_s"],
            signing_key=key, signing_state_file=str(state_file_for(p["signing_key_file"])) if key else "",
            autopilot_system_id=p["autopilot_system_id"],
            autopilot_component_id=p["autopilot_component_id"]), on_receive=self._rx_wake.trigger)
        return link

    def _start_link(self) -> None:
        """Start the link (udpin: a port in use is one UserError line, exit 2), then warn of a wide-open udpin."""
        self.link.start()
        exposed = exposure_warning(self.link.endpoint)
        if exposed:
            self.log.warning(exposed, throttle=False)

    def _setup_attitude_and_landing(self, p: dict) -> None:
        try:
            self.landing = LandingTargetSender(LandingTargetConfig(
                target_num=p["landing_target_id"], max_age_s=p["landing_target_max_age_s"],
                aim_m=tuple(p["landing_target_aim_m"]) if any(p["landing_target_aim_m"]) else None,
                size_m=tuple(p["landing_target_size_m"]),
                camera_rpy_deg=tuple(p["camera_rpy_deg"]), position_form=p["landing_target_position"])) \
                if p["landing_target"] else None
        except ValueError as exc:
            raise UserError(str(exc)) from None
        self.timesync = TimeSync(link_delay_s=p["attitude_link_delay_s"])
        self._timesync_pending: dict[int, float] = {}  # ts1 we sent -> monotonic send time
        self._timesync_last_s = -math.inf
        self.attitude = AttitudeStream(p["attitude_rate_hz"])
        self._imu_covariances = imu_covariances(p["attitude_stddev_deg"], p["gyro_stddev_dps"])
        self._stamp_errors: list[float] = []
        self._handlers = {"ATTITUDE_QUATERNION": self._on_attitude, "TIMESYNC": self._on_timesync}

    def _guard(self, fn: Callable) -> Callable:
        """``fn`` as a callback that never lets an exception reach the executor: logged, counted."""
        def guarded(*args: object) -> None:
            try:
                fn(*args)
            except Exception as exc:
                self.diag.error("callback_errors", f"{fn.__name__}: {type(exc).__name__}: {exc}")
                self.log.error(f"{fn.__name__} failed: {type(exc).__name__}: {exc}",
                               key=f"callback:{fn.__name__}:{type(exc).__name__}")
        guarded.__name__ = fn.__name__
        return guarded

    # ------------------------------------------------------------ poses
    def _waits_for_status(self) -> bool:
        """Hold poses for their status while a status publisher exists (or poses are already held)."""
        topic = self.p["status_topic"]
        if not topic or self.pairing.wait_s <= 0:
            return False
        if len(self.pairing):
            return True
        if self._status_publishers == 0:  # refreshed by _poll; looked up here until one is seen
            self._status_publishers = self.count_publishers(topic)
        return self._status_publishers > 0

    def _pose_publishers(self, topic: str) -> list[Publisher]:
        return [Publisher(fully_qualified(i.node_name, i.node_namespace), gid_hex(i.endpoint_gid))
                for i in self.get_publishers_info_by_topic(topic)]

    def _on_pose(self, msg: PoseStamped | PoseWithCovarianceStamped) -> None:
        if not self.gate.admits():
            self.diag.count("dropped_foreign_publisher")
            self.log.warning(f"pose refused: {self.gate.refusal()}", key="drop:foreign_publisher")
            return
        sample = conversions.pose_sample(msg)
        self._observe_clock()
        if not self._waits_for_status():
            self._forward(sample)
            return
        self.pairing.add(sample)
        self._release_held()

    def _release_held(self) -> None:
        for sample, matched, held_s in self.pairing.release():
            self._held_s.append(held_s)
            if not matched:
                self.diag.count("reset_counter_unmatched")
                self.log.warning(f"no VpsStatus with the stamp of a pose within {self.pairing.wait_s:g} s: "
                                 f"it goes out with reset_counter {self.bridge.reset.lookup(sample.stamp_ns)} "
                                 "(the newest before it)", key="reset_counter_unmatched")
            self._forward(sample)
        if len(self.pairing):
            if self._hold_timer.is_canceled():
                self._hold_timer.reset()
        elif not self._hold_timer.is_canceled():
            self._hold_timer.cancel()

    def _forward(self, sample: PoseSample) -> None:
        t_in = time.monotonic()
        d = self.bridge.process(sample, self.get_clock().now().nanoseconds, t_in, link_ready=self.link.connected)
        if d.covariance_note:
            kind = "covariance_fallback" if d.covariance_from == "configured" else "covariance_repaired"
            self.log.warning(d.covariance_note, key=kind)
        if d.dropped is not None:
            if d.dropped not in EXPECTED_DROPS:
                line = f"pose dropped: {d.dropped}" + (f" ({d.detail})" if d.detail else "")
                if d.dropped == "stale" and sample.stamp_ns < self.get_clock().now().nanoseconds - 3600 * 10**9:
                    line += "; stamps an hour or more behind the node clock: is the VPS on simulated time " \
                            "while this node is not (use_sim_time:=true)?"
                self.log.warning(line, key=f"drop:{d.dropped}")
                self.diag.last_error = line
            return
        sent = self.link.send(messages.vision_position_estimate(d.position))
        if d.speed is not None:
            sent = self.link.send(messages.vision_speed_estimate(d.speed)) and sent
        if not sent:
            self.diag.count("link_send_failed")  # transport closed, stream buffer full, or a message refused
        self._callback_s.append(time.monotonic() - t_in)

    def _observe_clock(self) -> None:
        """A backward step of the ROS clock: the core resets ordering and pairing; held poses (stamped on the
        old clock) are dropped; logged, and health says so for CLOCK_STEP_HEALTH_S."""
        step = self.bridge.observe_clock(self.get_clock().now().nanoseconds)
        if not step:
            return
        dropped = self.pairing.clear()
        if self.landing is not None:
            self.landing.clock_stepped_back()
        self._clock_step_mono = time.monotonic()
        self.log.warning(f"the ROS clock stepped back {step:.3f} s (bag replayed again, /clock restarted, NTP "
                         f"step?): pose order and status pairing reset, {dropped} held poses dropped",
                         key="clock_step_back")
        self._release_held()

    def _on_status(self, msg: VpsStatus) -> None:
        before = self.bridge.reset.latest if self.bridge.reset.seen else None
        self._observe_clock()
        stamp, now = header_stamp_ns(msg), self.get_clock().now().nanoseconds
        if not self.bridge.on_status(stamp, msg.reset_counter, now):
            line = (f"VpsStatus dropped: stamped {(stamp - now) * 1e-9:.3f} s ahead of the node clock "
                    f"(max_future_stamp_s {self.p['max_future_stamp_s']:g})")
            self.log.warning(line, key="status_future_stamp")
            self.diag.last_error = line
            return
        if before is not None and before != self.bridge.reset.latest:
            self.log.info(f"VPS reset counter {before} -> {self.bridge.reset.latest}", throttle=False)
        if len(self.pairing):
            self._release_held()

    # ------------------------------------------------------------ autopilot side
    def _header(self, frame_id: str = "") -> Header:
        return Header(stamp=self.get_clock().now().to_msg(), frame_id=frame_id)

    def _publish_state(self, state: LinkState, connected: bool) -> None:
        connected = connected and self._heartbeat is not None  # never "connected" without the heartbeat's content
        self.pub_state.publish(conversions.autopilot_state(
            self._header(), str(state), connected, self.url, self._heartbeat, self.link.heartbeat_age_s()))

    def _poll(self) -> None:
        now = time.monotonic()
        self._observe_clock()
        state, ap, generation = self.link.snapshot()
        if state == LinkState.CONNECTED and ap is not None and generation != self._hb_generation:
            self._hb_generation = generation  # the detecting heartbeat, before anything says "connected"
            self._heartbeat = messages.heartbeat_info(ap.heartbeat)
        if state != self._link_state:
            self._on_link_state(self._link_state, state, ap)
            self._link_state = state
            self._publish_state(state, state == LinkState.CONNECTED and ap is not None)
        if generation != self._generation and ap is not None:
            self._generation = generation
            self.announcer.on_autopilot(now)
            for msg_id, rate in ((mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED, self.p["local_position_rate_hz"]),
                                 (mavlink2.MAVLINK_MSG_ID_EKF_STATUS_REPORT, self.p["ekf_status_rate_hz"])):
                if rate > 0:
                    self.link.send(messages.set_message_interval(ap.system_id, ap.component_id, msg_id, rate))
            self._request_attitude(ap, now, new_autopilot=True)
        elif ap is not None and state == LinkState.CONNECTED:
            self._request_attitude(ap, now, new_autopilot=False)
        if self.origin is not None and ap is not None and self.announcer.due(now):
            usec = time.time_ns() // 1000
            self.link.send(messages.set_gps_global_origin(ap.system_id, self.origin, usec))
            self.link.send(messages.set_home_position(ap.system_id, self.origin, usec))
            self.announcer.sent(now)
            self.diag.count("origin sent")
            self.log.info(
                f"sent EKF origin / home {self.origin.latitude_deg:.7f}, {self.origin.longitude_deg:.7f}, "
                f"{self.origin.altitude_m:.1f} m (attempt {self.announcer.attempts})")
        self._drain()
        for st in self.statustext.expire(now):
            self._publish_text(st)
        if self.p["status_topic"]:
            self._status_publishers = self.count_publishers(self.p["status_topic"])
        self.gate.refresh()
        self._mirror_counters(state)

    def _drain(self) -> None:
        for t, m in self.link.drain_received():
            self._on_autopilot_message(t, m)

    def _ros_ns_at(self, t_mono: float) -> int:
        """ROS time of a monotonic instant just past (a message's arrival, read by the link thread)."""
        return self.get_clock().now().nanoseconds - round((time.monotonic() - t_mono) * 1e9)

    def _request_attitude(self, ap: object, now: float, new_autopilot: bool) -> None:
        if not self.attitude.request_due(now, new_autopilot):
            return
        if not new_autopilot:
            self.diag.count("attitude_rerequests")
            self.log.warning(f"no ATTITUDE_QUATERNION for {self.attitude.stall_s:g} s: requesting it again at "
                             f"{self.attitude.rate_hz:g} Hz", key="attitude_stalled")
        self.attitude.requested(now)
        self.link.send(messages.set_message_interval(
            ap.system_id, ap.component_id, mavlink2.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, self.attitude.rate_hz))

    def _send_timesync(self) -> None:
        if not self.link.connected:
            return
        now_ns = self.get_clock().now().nanoseconds
        if now_ns <= 0:
            return  # no /clock yet under use_sim_time
        cutoff = time.monotonic() - 10.0
        self._timesync_pending = {k: v for k, v in self._timesync_pending.items() if v > cutoff}
        self._timesync_pending[now_ns] = self._timesync_last_s = time.monotonic()
        if self.link.send(messages.timesync_request(now_ns)):
            self.diag.count("timesync_sent")

    def _on_timesync(self, t: float, m: object) -> None:
        if m.tc1 == 0:  # the autopilot asks for our time
            self.link.send(messages.timesync_answer(m, self._ros_ns_at(t)))
            self.diag.count("timesync_answered")
            return
        if self._timesync_pending.pop(m.ts1, None) is None:
            self.diag.count("timesync_unmatched")  # not an answer to one of ours (or a late duplicate)
            return
        before = self.timesync.resets
        if self.timesync.on_answer(m.ts1, m.tc1, self._ros_ns_at(t)):
            self.diag.count("timesync_answers")
            if self.timesync.resets != before:
                self.diag.count("timesync_resets")
                self.log.warning("TIMESYNC: the autopilot's clock jumped (reboot?): offset estimate restarted",
                                 key="timesync_reset")
        else:
            self.diag.count("timesync_rejected")

    def _on_attitude(self, t: float, m: object) -> None:
        a = messages.attitude_quaternion(m)
        try:
            q, w = imu_from_attitude(a.q_wxyz, a.rates_frd)
        except ValueError as exc:
            self.diag.count("attitude_bad")
            self.log.warning(f"ATTITUDE_QUATERNION refused: {exc}", key="attitude_bad")
            return
        self.attitude.received(time.monotonic())
        t_recv = self._ros_ns_at(t)
        stamp, source = self.timesync.stamp_ns(a.time_boot_ms, t_recv)
        if source == "stale":
            self.diag.count("attitude_stamp_implausible")
            self.log.warning("ATTITUDE_QUATERNION's time_boot_ms does not fit the TIMESYNC offset (autopilot "
                             "rebooted?): stamped on arrival, asking for the time again", key="attitude_stale_sync")
            if time.monotonic() - self._timesync_last_s > 0.2:
                self._send_timesync()
        self._stamp_errors.append((t_recv - stamp) / 1e6)
        self.pub_imu.publish(conversions.imu(self.p["attitude_frame_id"], ImuSample(
            stamp, tuple(q), tuple(w), source), self._imu_covariances))
        self.diag.count("attitude_received")

    def _on_tf_static(self, msg: TFMessage) -> None:
        board, target = self.p["landing_target_board_frame_id"], self.p["landing_target_frame_id"]
        for tf in msg.transforms:
            if tf.header.frame_id == board and tf.child_frame_id == target:
                r, t = tf.transform.rotation, tf.transform.translation
                R = matrix_from_quaternion((r.x, r.y, r.z, r.w))
                if self.landing.set_centre(R, np.array([t.x, t.y, t.z])):
                    a = self.landing.aim_m
                    self.log.info(f"landing target: aiming at the pad's centre ({a[0]:.3f}, {a[1]:.3f}, {a[2]:.3f}) m "
                                  f"in {target}, from /tf_static {board} -> {target}", throttle=False)

    def _on_target_pose(self, msg: PoseStamped) -> None:
        p, q = msg.pose.position, msg.pose.orientation
        lt, reason = self.landing.process(header_stamp_ns(msg), (p.x, p.y, p.z), (q.x, q.y, q.z, q.w),
                                          self.get_clock().now().nanoseconds, link_ready=self.link.connected)
        if lt is None:
            if reason != "link_down":
                self.log.warning(f"landing target not sent: {reason}", key=f"landing_target:{reason}")
            return
        if not self.link.send(messages.landing_target(lt)):
            self.diag.count("link_send_failed")

    def _mirror_counters(self, state: LinkState) -> None:
        """Copy the core's and the link's counters into the diagnostics (rates follow from them), and the health."""
        d = self.diag
        for k, v in self.bridge.counters.items():
            d.counters[k] = v
        if self.landing is not None:
            for k, v in self.landing.counters.items():
                d.counters[k] = v
        st = self.link.stats()
        self._health(state, st.open_failures)
        for k in ("heartbeats_sent", "tx_messages", "tx_bytes", "tx_no_peer", "tx_dropped", "tx_errors",
                  "rx_messages", "rx_bad", "rx_bad_signature", "rx_unsigned", "rx_replayed", "rx_foreign",
                  "peer_locks", "peer_takeovers", "signing_state_saves", "signing_state_errors",
                  "opens", "open_failures", "autopilot_losses",
                  "autopilot_heartbeats", "thread_restarts"):
            d.counters[f"link_{k}"] = getattr(st, k)
        for kind, n in st.errors.items():
            d.counters[f"link_errors_{kind}"] = n
            if n == self._link_errors.get(kind, 0):
                continue
            self._link_errors[kind] = n
            if kind not in self._logged_error_kinds:  # once per kind until the link recovers
                self._logged_error_kinds.add(kind)
                self.log.warning(f"link {self.url}: {st.error_messages.get(kind, kind)}; retrying with back-off "
                                 f"(counted as link_errors_{kind})", throttle=False)

    def _health(self, state: LinkState, open_failures: int) -> None:
        d = self.diag
        if state in (LinkState.OPENING, LinkState.CLOSED) and open_failures:
            d.status(ERROR, f"cannot open {self.url}: {self.link.last_error}")
        elif state == LinkState.LOST:
            d.status(ERROR, "autopilot lost, reconnecting")
        elif state != LinkState.CONNECTED:
            d.status(WARN, "waiting for autopilot heartbeat")
        else:
            d.status(OK, "forwarding poses")  # the heartbeat and pose flows judge the rest
        if self.gate.problem:  # a second publisher, or the wrong one, on the pose topic
            d.status(ERROR, self.gate.problem)
        elif d.level < WARN and time.monotonic() - self._clock_step_mono < CLOCK_STEP_HEALTH_S:
            d.status(WARN, f"ROS clock stepped back {self.bridge.last_clock_step_s:.1f} s: pose order and "
                           "status pairing reset")

    def _on_link_state(self, old: LinkState, new: LinkState, ap: object) -> None:
        if new == LinkState.CONNECTED:
            self._logged_error_kinds.clear()
            who = f"system {ap.system_id} component {ap.component_id}" if ap is not None else "?"
            self.log.info(f"autopilot detected ({who}) on {self.url}")
        elif new == LinkState.LOST:
            self.log.warning(f"autopilot lost on {self.url}: {self.link.last_error}; reconnecting")
        elif new == LinkState.OPENING and old != LinkState.CLOSED:
            self.log.warning(f"link {self.url} closed: {self.link.last_error}; reconnecting")

    def _on_autopilot_message(self, t: float, m: object) -> None:
        mtype = m.get_type()
        ap = self.link.autopilot
        if ap is not None and m.get_srcComponent() != ap.component_id and mtype != "STATUSTEXT":
            return
        handler = self._handlers.get(mtype)
        if handler is not None:
            handler(t, m)
        elif mtype == "HEARTBEAT":
            hb = messages.heartbeat_info(m)
            prev, self._heartbeat = self._heartbeat, hb
            if prev is None or (prev.mode, prev.armed) != (hb.mode, hb.armed):
                self.log.info(f"autopilot mode {hb.mode}, {'armed' if hb.armed else 'disarmed'}", throttle=False)
            state = self.link.state
            self._publish_state(state, state == LinkState.CONNECTED)
        elif mtype == "EKF_STATUS_REPORT":
            self.pub_ekf.publish(conversions.ekf_status(self._header(), messages.ekf_status(m)))
        elif mtype == "LOCAL_POSITION_NED":
            self.pub_local.publish(conversions.local_position(
                self._header(self.p["autopilot_frame_id"]), messages.local_position(m)))
        elif mtype == "STATUSTEXT":
            for st in self.statustext.feed(m, t):
                self._publish_text(st)
        elif mtype == "GPS_GLOBAL_ORIGIN":
            if self.origin is not None and not self.announcer.confirmed:
                self.log.info("autopilot confirmed the EKF origin (GPS_GLOBAL_ORIGIN)", throttle=False)
            self.announcer.confirm()
        elif (mtype == "COMMAND_ACK" and m.command == mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL
              and m.result != mavlink2.MAV_RESULT_ACCEPTED):
            self.diag.count("message interval refused")

    def _publish_text(self, st: messages.StatusText) -> None:
        self.pub_text.publish(conversions.status_text(self._header(), st))
        line = f"autopilot: {st.text}"
        if st.severity <= mavlink2.MAV_SEVERITY_ERROR:
            self.log.error(line)
        elif st.severity <= mavlink2.MAV_SEVERITY_WARNING:
            self.log.warning(line)
        else:
            self.log.info(line)

    # ------------------------------------------------------------ diagnostics
    def _update_diagnostics(self) -> None:
        d = self.diag
        state = self.link.state
        d.set("link_state", str(state))
        d.set("autopilot_heartbeat_age_s", self.link.heartbeat_age_s())
        peer = self.link.peer
        d.set("autopilot_address", f"{peer[0]}:{peer[1]}" if peer else "none (UDP: not locked yet)"
              if self.link.endpoint.kind in ("udpin", "udpout") else "point to point")
        d.set("pose_publishers", self.gate.describe())
        hb = self._heartbeat
        if hb is not None and self.link.connected:
            d.set("autopilot", f"{hb.system_id}/{hb.component_id} {hb.mode} {'armed' if hb.armed else 'disarmed'}")
        reset = self.bridge.reset
        d.set("reset_counter", reset.latest)
        d.set("reset_counter_source", self.p["status_topic"] if reset.seen else
              f"none: no VpsStatus received on '{self.p['status_topic']}', reset_counter stays 0")
        if self.origin is not None:
            a = self.announcer
            d.set("origin", "confirmed" if a.confirmed else f"sent {a.attempts}x, unconfirmed")
        if self._callback_s:
            d.set("pose_callback_max_ms", 1000.0 * max(self._callback_s))
            self._callback_s.clear()
        if self._held_s:
            d.set("pose_held_max_ms", 1000.0 * max(self._held_s))
            self._held_s.clear()
        if self.link.last_error:
            d.set("link_last_error", self.link.last_error)
        ts = self.timesync
        d.set("attitude_stamp_source", ts.source)
        if ts.best is not None:
            d.set("timesync_offset_ms", ts.best.offset_ns / 1e6)
            d.set("timesync_rtt_ms", ts.best.rtt_ns / 1e6)
        if self._stamp_errors:  # arrival minus stamp: the link's delay as TIMESYNC sees it
            d.set("attitude_age_at_arrival_max_ms", max(self._stamp_errors))
            self._stamp_errors.clear()


def main(argv: Sequence[str] | None = None) -> int:
    return run_node(BridgeNode, "Forward VPS poses to an ArduPilot autopilot as MAVLink VISION_POSITION_ESTIMATE.",
                    argv, parameters_help=PARAMETERS.help())


if __name__ == "__main__":
    raise SystemExit(main())
