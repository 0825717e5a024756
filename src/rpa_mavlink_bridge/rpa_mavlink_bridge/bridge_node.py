"""bridge_node: VPS poses in, VISION_POSITION_ESTIMATE out, autopilot feedback back on ROS.

Subscribes (relative names, RELIABLE_QOS):
  vps/vehicle/pose_cov  geometry_msgs/PoseWithCovarianceStamped  (input_type "pose_cov", the default)
  vps/vehicle/pose      geometry_msgs/PoseStamped                (input_type "pose")
  vps/status            rpa_interfaces/VpsStatus                 (reset_counter; parameter status_topic)
Publishes:
  autopilot/state           rpa_interfaces/AutopilotState        (each heartbeat and link-state change)
  autopilot/ekf_status      rpa_interfaces/AutopilotEkfStatus    (EKF_STATUS_REPORT)
  autopilot/local_position  rpa_interfaces/AutopilotLocalPosition (LOCAL_POSITION_NED, converted to ENU)
  autopilot/statustext      rpa_interfaces/AutopilotStatusText   (STATUSTEXT)
  /diagnostics              rates, drops by reason, link state, reset-counter source

The node only translates: decisions are :class:`~rpa_mavlink_bridge.bridge.VisionBridge`'s,
MAVLink I/O is :class:`~rpa_mavlink_bridge.link.MavlinkLink`'s background thread, so no
callback ever waits on the link.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence

from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from rclpy.node import Node
from rpa_common.diagnostics import ERROR, OK, WARN, Diagnostics
from rpa_common.errors import UserError
from rpa_common.node_main import run_node
from rpa_common.qos import RELIABLE_QOS
from std_msgs.msg import Header

from rpa_common import params
from rpa_interfaces.msg import (
    AutopilotEkfStatus,
    AutopilotLocalPosition,
    AutopilotState,
    AutopilotStatusText,
    VpsStatus,
)
from rpa_mavlink_bridge import conversions, messages
from rpa_mavlink_bridge.bridge import (
    COVARIANCE_SOURCES,
    EXPECTED_DROPS,
    BridgeConfig,
    Origin,
    OriginAnnouncer,
    VisionBridge,
)
from rpa_mavlink_bridge.link import (
    MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY,
    LinkConfig,
    LinkState,
    MavlinkLink,
    load_signing_key,
)

DEFAULT_TOPICS = {"pose_cov": "vps/vehicle/pose_cov", "pose": "vps/vehicle/pose"}

# name, default, description, extra arguments of rpa_common.params.declare
PARAMETERS: tuple[tuple[str, object, str, dict], ...] = (
    ("input_type", "pose_cov", "input message type: pose_cov (PoseWithCovarianceStamped) or pose (PoseStamped)",
     {"choices": ("pose_cov", "pose")}),
    ("pose_topic", "", "input topic; empty = vps/vehicle/pose_cov or vps/vehicle/pose by input_type", {}),
    ("status_topic", "vps/status", "rpa_interfaces/VpsStatus topic giving reset_counter; empty = none", {}),
    ("url", "udpin:127.0.0.1:14550", "link: udpout:HOST:PORT, udpin:HOST:PORT, tcp:HOST:PORT or /dev/ttyAMA0", {}),
    ("baud", 921600, "serial baud rate (ArduPilot SERIALn_BAUD 921 = 921600)",
     {"min_value": 1200, "max_value": 4000000}),
    ("system_id", 1, "our MAVLink system id (usually the vehicle's own, 1)", {"min_value": 1, "max_value": 255}),
    ("component_id", MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY, "our MAVLink component id (197 = VISUAL_INERTIAL_ODOMETRY)",
     {"min_value": 1, "max_value": 255}),
    ("autopilot_system_id", 0, "system id of the autopilot to follow; 0 = the first one heard",
     {"min_value": 0, "max_value": 255}),
    ("heartbeat_rate_hz", 1.0, "HEARTBEAT rate", {"min_value": 0.1, "max_value": 10.0}),
    ("autopilot_timeout_s", 3.0, "autopilot counts as lost after this long without its heartbeat (then reconnect)",
     {"min_value": 0.5, "max_value": 60.0}),
    ("reconnect_period_s", 1.0, "wait between attempts to (re)open the link", {"min_value": 0.1, "max_value": 60.0}),
    ("signing_key_file", "", "MAVLink 2 signing key file (32 bytes, 64 hex digits or a passphrase); empty = off", {}),
    ("require_autopilot", True, "send poses only while an autopilot heartbeat is current", {}),
    ("rate_cap_hz", 30.0, "maximum VISION_POSITION_ESTIMATE rate (ArduPilot needs >= 4 Hz, fuses <= 50 Hz)",
     {"min_value": 1.0, "max_value": 100.0}),
    ("pose_timeout_s", 0.3, "poses older than this (header stamp vs node clock) are dropped, never sent",
     {"min_value": 0.01, "max_value": 5.0}),
    ("expected_frame_id", "map", "frame_id a pose must have; empty = accept any", {}),
    ("covariance_source", "message", "message (fallback: configured), configured, or unknown (NaN)",
     {"choices": COVARIANCE_SOURCES}),
    ("position_noise_m", 0.05, "1-sigma position noise used when the message has no usable covariance",
     {"min_value": 1e-4, "max_value": 100.0}),
    ("roll_pitch_noise_deg", 2.0, "1-sigma roll/pitch noise used when the message has none",
     {"min_value": 0.01, "max_value": 90.0}),
    ("yaw_noise_deg", 3.0, "1-sigma yaw noise used when the message has none", {"min_value": 0.01, "max_value": 180.0}),
    ("send_speed", False, "also send VISION_SPEED_ESTIMATE from successive poses", {}),
    ("set_origin", False, "send SET_GPS_GLOBAL_ORIGIN and SET_HOME_POSITION once the autopilot is seen", {}),
    ("origin_latitude_deg", 0.0, "EKF origin latitude (WGS84)", {"min_value": -90.0, "max_value": 90.0}),
    ("origin_longitude_deg", 0.0, "EKF origin longitude (WGS84)", {"min_value": -180.0, "max_value": 180.0}),
    ("origin_altitude_m", 0.0, "EKF origin altitude (AMSL)", {"min_value": -1000.0, "max_value": 10000.0}),
    ("origin_retry_period_s", 5.0, "repeat the origin until GPS_GLOBAL_ORIGIN comes back, this often",
     {"min_value": 0.1, "max_value": 600.0}),
    ("origin_max_attempts", 10, "give up repeating the origin after this many sends",
     {"min_value": 1, "max_value": 1000}),
    ("local_position_rate_hz", 5.0, "request LOCAL_POSITION_NED at this rate; 0 = do not request",
     {"min_value": 0.0, "max_value": 50.0}),
    ("ekf_status_rate_hz", 2.0, "request EKF_STATUS_REPORT at this rate; 0 = do not request",
     {"min_value": 0.0, "max_value": 50.0}),
    ("autopilot_frame_id", "map", "frame_id of autopilot/local_position (ENU)", {}),
)

PARAMETERS_HELP = "Parameters:\n" + "\n".join(f"  {n:<24} {d!r:<24} {desc}" for n, d, desc, _ in PARAMETERS)


class BridgeNode(Node):
    def __init__(self) -> None:
        super().__init__("mavlink_bridge")
        p = {name: params.declare(self, name, default, desc, **kw) for name, default, desc, kw in PARAMETERS}
        self.p = p
        try:
            self.bridge = VisionBridge(BridgeConfig(
                rate_cap_hz=p["rate_cap_hz"], pose_timeout_s=p["pose_timeout_s"],
                expected_frame_id=p["expected_frame_id"], covariance_source=p["covariance_source"],
                position_noise_m=p["position_noise_m"], roll_pitch_noise_rad=math.radians(p["roll_pitch_noise_deg"]),
                yaw_noise_rad=math.radians(p["yaw_noise_deg"]), send_speed=p["send_speed"],
                require_autopilot=p["require_autopilot"]))
            self.origin = Origin(p["origin_latitude_deg"], p["origin_longitude_deg"], p["origin_altitude_m"]) \
                if p["set_origin"] else None
        except ValueError as exc:
            raise UserError(str(exc)) from None
        if p["rate_cap_hz"] < 4.0:
            self.get_logger().warning(f"rate_cap_hz {p['rate_cap_hz']} is below the 4 Hz ArduPilot needs")
        key = load_signing_key(p["signing_key_file"]) if p["signing_key_file"] else None
        self.link = MavlinkLink(LinkConfig(
            url=p["url"], baud=p["baud"], system_id=p["system_id"], component_id=p["component_id"],
            heartbeat_rate_hz=p["heartbeat_rate_hz"], autopilot_timeout_s=p["autopilot_timeout_s"],
            reconnect_period_s=p["reconnect_period_s"], signing_key=key,
            autopilot_system_id=p["autopilot_system_id"]))
        self.url = str(self.link.endpoint)
        self.announcer = OriginAnnouncer(p["origin_retry_period_s"], p["origin_max_attempts"])
        self.statustext = messages.StatusTextAssembler()
        self._generation = 0
        self._link_state = LinkState.CLOSED
        self._heartbeat: messages.HeartbeatInfo | None = None
        self._last_pose_mono = math.nan
        self._callback_s: list[float] = []

        self.diag = Diagnostics(self, "mavlink bridge", hardware_id=self.url)
        self.diag.set("url", self.url)
        self.diag.set("input_type", p["input_type"])
        self.diag.set("signing", "on" if key else "off")
        self.pub_state = self.create_publisher(AutopilotState, "autopilot/state", RELIABLE_QOS)
        self.pub_ekf = self.create_publisher(AutopilotEkfStatus, "autopilot/ekf_status", RELIABLE_QOS)
        self.pub_local = self.create_publisher(AutopilotLocalPosition, "autopilot/local_position", RELIABLE_QOS)
        self.pub_text = self.create_publisher(AutopilotStatusText, "autopilot/statustext", RELIABLE_QOS)
        topic = p["pose_topic"] or DEFAULT_TOPICS[p["input_type"]]
        msg_type = PoseWithCovarianceStamped if p["input_type"] == "pose_cov" else PoseStamped
        self.create_subscription(msg_type, topic, self._on_pose, RELIABLE_QOS)
        if p["status_topic"]:
            self.create_subscription(VpsStatus, p["status_topic"], self._on_status, RELIABLE_QOS)
        self.create_timer(0.05, self._poll)
        self.create_timer(1.0, self._update_diagnostics)
        self.link.start()
        self.get_logger().info(
            f"bridging {topic} ({msg_type.__name__}) -> VISION_POSITION_ESTIMATE on {self.url} as "
            f"{p['system_id']}/{p['component_id']}, cap {p['rate_cap_hz']:g} Hz, signing {'on' if key else 'off'}")

    def close(self) -> None:
        self.link.close()

    # ------------------------------------------------------------ poses
    def _on_pose(self, msg: PoseStamped | PoseWithCovarianceStamped) -> None:
        t_in = time.monotonic()
        d = self.bridge.process(conversions.pose_sample(msg), self.get_clock().now().nanoseconds, t_in,
                                link_ready=self.link.connected)
        self._last_pose_mono = t_in
        if d.dropped is not None:
            if d.dropped not in EXPECTED_DROPS:
                self.get_logger().warning(f"pose dropped: {d.dropped}", throttle_duration_sec=2.0)
                self.diag.last_error = f"pose dropped: {d.dropped}"
            return
        sent = self.link.send(messages.vision_position_estimate(d.position))
        if d.speed is not None:
            sent = self.link.send(messages.vision_speed_estimate(d.speed)) and sent
        if not sent:
            self.diag.count("link_send_failed")  # transport closed or stream buffer full (see link_tx_dropped)
        self._callback_s.append(time.monotonic() - t_in)

    def _on_status(self, msg: VpsStatus) -> None:
        before = self.bridge.reset.latest if self.bridge.reset.seen else None
        self.bridge.on_status(conversions.stamp_ns(msg.header.stamp), msg.reset_counter)
        if before is not None and before != self.bridge.reset.latest:
            self.get_logger().info(f"VPS reset counter {before} -> {self.bridge.reset.latest}")

    # ------------------------------------------------------------ autopilot side
    def _header(self, frame_id: str = "") -> Header:
        return Header(stamp=self.get_clock().now().to_msg(), frame_id=frame_id)

    def _publish_state(self) -> None:
        self.pub_state.publish(conversions.autopilot_state(
            self._header(), str(self.link.state), self.link.connected, self.url, self._heartbeat,
            self.link.heartbeat_age_s()))

    def _poll(self) -> None:
        now = time.monotonic()
        state = self.link.state
        if state != self._link_state:
            self._on_link_state(self._link_state, state)
            self._link_state = state
            self._publish_state()
        ap = self.link.autopilot
        if self.link.generation != self._generation and ap is not None:
            self._generation = self.link.generation
            self.announcer.on_autopilot(now)
            for msg_id, rate in ((mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED, self.p["local_position_rate_hz"]),
                                 (mavlink2.MAVLINK_MSG_ID_EKF_STATUS_REPORT, self.p["ekf_status_rate_hz"])):
                if rate > 0:
                    self.link.send(messages.set_message_interval(ap.system_id, ap.component_id, msg_id, rate))
        if self.origin is not None and ap is not None and self.announcer.due(now):
            usec = time.time_ns() // 1000
            self.link.send(messages.set_gps_global_origin(ap.system_id, self.origin, usec))
            self.link.send(messages.set_home_position(ap.system_id, self.origin, usec))
            self.announcer.sent(now)
            self.diag.count("origin sent")
            self.get_logger().info(
                f"sent EKF origin / home {self.origin.latitude_deg:.7f}, {self.origin.longitude_deg:.7f}, "
                f"{self.origin.altitude_m:.1f} m (attempt {self.announcer.attempts})")
        for t, m in self.link.drain_received():
            self._on_autopilot_message(t, m)
        for st in self.statustext.expire(now):
            self._publish_text(st)
        self._mirror_counters()

    def _mirror_counters(self) -> None:
        """Copy the core's and the link's counters into the diagnostics (rates follow from them)."""
        d = self.diag
        for k, v in self.bridge.counters.items():
            d.counters[k] = v
        st = self.link.stats()
        for k in ("heartbeats_sent", "tx_messages", "tx_bytes", "tx_no_peer", "tx_dropped", "rx_messages", "rx_bad",
                  "rx_bad_signature", "opens", "open_failures", "autopilot_losses"):
            d.counters[f"link_{k}"] = getattr(st, k)

    def _on_link_state(self, old: LinkState, new: LinkState) -> None:
        log = self.get_logger()
        if new == LinkState.CONNECTED:
            ap = self.link.autopilot
            who = f"system {ap.system_id} component {ap.component_id}" if ap else "?"
            log.info(f"autopilot detected ({who}) on {self.url}")
        elif new == LinkState.LOST:
            log.warning(f"autopilot lost on {self.url}: {self.link.last_error}; reconnecting")
        elif new == LinkState.OPENING and old != LinkState.CLOSED:
            log.warning(f"link {self.url} closed: {self.link.last_error}; reconnecting")

    def _on_autopilot_message(self, t: float, m: object) -> None:
        mtype = m.get_type()
        ap = self.link.autopilot
        if ap is not None and m.get_srcComponent() != ap.component_id and mtype != "STATUSTEXT":
            return
        if mtype == "HEARTBEAT":
            hb = messages.heartbeat_info(m)
            prev, self._heartbeat = self._heartbeat, hb
            if prev is None or (prev.mode, prev.armed) != (hb.mode, hb.armed):
                self.get_logger().info(f"autopilot mode {hb.mode}, {'armed' if hb.armed else 'disarmed'}")
            self._publish_state()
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
                self.get_logger().info("autopilot confirmed the EKF origin (GPS_GLOBAL_ORIGIN)")
            self.announcer.confirm()
        elif (mtype == "COMMAND_ACK" and m.command == mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL
              and m.result != mavlink2.MAV_RESULT_ACCEPTED):
            self.diag.count("message interval refused")

    def _publish_text(self, st: messages.StatusText) -> None:
        self.pub_text.publish(conversions.status_text(self._header(), st))
        log = self.get_logger()
        line = f"autopilot: {st.text}"
        if st.severity <= mavlink2.MAV_SEVERITY_ERROR:
            log.error(line)
        elif st.severity <= mavlink2.MAV_SEVERITY_WARNING:
            log.warning(line)
        else:
            log.info(line)

    # ------------------------------------------------------------ diagnostics
    def _update_diagnostics(self) -> None:
        d = self.diag
        st = self.link.stats()
        state = self.link.state
        d.set("link_state", str(state))
        d.set("autopilot_heartbeat_age_s", self.link.heartbeat_age_s())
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
        if self.link.last_error:
            d.set("link_last_error", self.link.last_error)
        pose_age = time.monotonic() - self._last_pose_mono
        if state in (LinkState.OPENING, LinkState.CLOSED) and st.open_failures:
            d.status(ERROR, f"cannot open {self.url}")
        elif state == LinkState.LOST:
            d.status(WARN, "autopilot lost, reconnecting")
        elif state != LinkState.CONNECTED:
            d.status(WARN, "waiting for autopilot heartbeat")
        elif not pose_age <= max(1.0, self.p["pose_timeout_s"]):
            d.status(WARN, "no poses")
        else:
            d.status(OK, "forwarding poses")


def main(argv: Sequence[str] | None = None) -> int:
    return run_node(BridgeNode, "Forward VPS poses to an ArduPilot autopilot as MAVLink VISION_POSITION_ESTIMATE.",
                    argv, parameters_help=PARAMETERS_HELP)


if __name__ == "__main__":
    raise SystemExit(main())
