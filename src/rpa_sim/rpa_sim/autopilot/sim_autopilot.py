"""``sim_autopilot``: a stand-in ArduCopter for the simulated flight (no Pixhawk attached).

It is a real pymavlink endpoint (:class:`rpa_sim.autopilot.peer.AutopilotPeer`): it
sends ArduCopter HEARTBEATs in the chosen mode, confirms SET_GPS_GLOBAL_ORIGIN with
GPS_GLOBAL_ORIGIN, decodes every VISION_POSITION_ESTIMATE the bridge sends, and
echoes the newest one back as LOCAL_POSITION_NED at 5 Hz (as if its EKF fused it),
so the bridge's feedback topics carry data. On exit it prints what an EKF would
care about: message rate, gaps longer than ArduPilot's 300 ms health timeout,
resets, and whether any covariance claimed certainty (all zeros).

With ``--ground-truth`` it also joins the ROS graph (rclpy, ``use_sim_time`` as the flight
runs) and reads the sim camera's ground truth (``camera/ground_truth/target_pose``, the
target in the camera frame at each frame's stamp, from the very trajectory the camera
renders). From it, :class:`GroundTruth` knows the vehicle's true attitude
(``T_base_in_map = T_board_in_map @ T_target_in_board @ T_cam_in_target @ T_base_in_cam``,
orientation only), which it streams as ATTITUDE_QUATERNION at the interval the bridge asks for
(slerp between frames, with ``--attitude-noise-deg``, ``--attitude-bias-deg`` and
``--attitude-latency-s``), its boot clock and its TIMESYNC answers running on ROS time; and it
judges each LANDING_TARGET against the truth at its ``time_usec`` (the image stamp): the angle
error, the last LANDING_TARGET's offset (true and as sent), and where the scripted trajectory ended
(the pad relative to the camera at the last frame: the trajectory's own, not a measured touchdown).
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import time
from collections import deque
from collections.abc import Callable, Sequence
from pathlib import Path

from rpa_common.cli import SignalStop, cli_main, parse_cli_args
from rpa_common.errors import UserError

from rpa_mavlink_bridge.landing import CAMERA_DOWN_RPY_DEG  # vps_node's default camera_rpy_deg

EKF_TIMEOUT_S = 0.3  # ArduPilot: external navigation unhealthy after 300 ms without data


class GroundTruth:
    """The sim's truth from the camera's ground truth (no ROS): attitude at any instant between two
    frames, and the landing target's true direction at a frame's stamp."""

    def __init__(self, camera_rpy_deg=CAMERA_DOWN_RPY_DEG, board_rpy_deg=(0.0, 0.0, 0.0),
                 aim_m=(0.0, 0.0, 0.0), noise_deg: float = 0.0, bias_deg=(0.0, 0.0), seed: int = 0,
                 history: int = 600) -> None:
        import numpy as np
        from rpa_common.rotations import matrix_from_euler_zyx

        self._np = np
        r, p, y = (math.radians(v) for v in camera_rpy_deg)
        self.R_cam_in_base = matrix_from_euler_zyx(r, p, y)
        r, p, y = (math.radians(v) for v in board_rpy_deg)
        self.R_target_in_map = matrix_from_euler_zyx(r, p, y) @ np.diag([1.0, -1.0, -1.0])
        self.aim = np.asarray(aim_m, dtype=float)
        self.noise_rad = math.radians(noise_deg)
        self.bias_rad = np.array([math.radians(bias_deg[0]), math.radians(bias_deg[1]), 0.0])
        self._rng = np.random.default_rng(seed)
        self.frames: dict[int, tuple] = {}  # stamp_ns -> (R_target_in_cam, t)
        self._stamps: list[int] = []
        self._history = history
        self.angle_errors_deg: list[float] = []
        self.sent: deque = deque(maxlen=400)  # (true instant ns, q_wxyz sent) of each ATTITUDE_QUATERNION
        self.n_sent = 0
        self.stamp_errors_ms: list[float] = []  # autopilot/imu stamp minus the sample's true instant
        self.imu_unmatched = 0
        self.last_target: tuple | None = None  # (stamp, measured FRD xyz, true FRD xyz, distance)

    def add_frame(self, stamp_ns: int, R_target_in_cam, t) -> None:
        import bisect

        if stamp_ns in self.frames:
            return
        self.frames[stamp_ns] = (self._np.asarray(R_target_in_cam, dtype=float), self._np.asarray(t, dtype=float))
        bisect.insort(self._stamps, stamp_ns)
        while len(self._stamps) > self._history:
            self.frames.pop(self._stamps.pop(0), None)

    def _R_base_in_map(self, stamp_ns: int):
        R_tc = self.frames[stamp_ns][0]
        return self.R_target_in_map @ R_tc.T @ self.R_cam_in_base.T

    def attitude(self, t_ns: int):
        """``((w, x, y, z) FRD in NED, FRD rates)`` at ``t_ns``, with the configured noise and bias; None
        until a frame at or after ``t_ns`` has arrived (or before the first)."""
        import bisect

        from rpa_common.rotations import (
            frd_to_flu,
            orientation_enu_to_ned,
            quat_wxyz_from_xyzw,
            quaternion_from_matrix,
            slerp,
            so3_exp,
            so3_log,
        )

        s = self._stamps
        i = bisect.bisect_left(s, t_ns)
        if i == 0 or i >= len(s):
            return None
        a, b = s[i - 1], s[i]
        Ra, Rb = self._R_base_in_map(a), self._R_base_in_map(b)
        qa, qb = quaternion_from_matrix(Ra), quaternion_from_matrix(Rb)
        from rpa_common.rotations import matrix_from_quaternion

        R = matrix_from_quaternion(slerp(qa, qb, (t_ns - a) / (b - a)))
        rates_flu = so3_log(Ra.T @ Rb) / ((b - a) / 1e9)
        R_ned = orientation_enu_to_ned(R)
        err = self.bias_rad + (self._rng.normal(0.0, self.noise_rad, 3) if self.noise_rad > 0 else 0.0)
        R_ned = R_ned @ so3_exp(err)
        q = quat_wxyz_from_xyzw(quaternion_from_matrix(R_ned))
        return tuple(float(c) for c in q), tuple(float(c) for c in frd_to_flu(rates_flu))

    def attitude_sent(self, t_ns: int, q_wxyz) -> None:
        self.sent.append((t_ns, self._np.asarray(q_wxyz, dtype=float)))
        self.n_sent += 1

    def imu_received(self, stamp_ns: int, q_wxyz_ned) -> None:
        """Judge one autopilot/imu stamp: find the sample it came from by its orientation (unique: each
        sample differs by motion and noise; an ambiguous match is skipped) and compare the instants."""
        np = self._np
        q = np.asarray(q_wxyz_ned, dtype=float)
        d = sorted((min(np.linalg.norm(q - s), np.linalg.norm(q + s)), t) for t, s in self.sent)
        if not d or d[0][0] > 1e-5 or (len(d) > 1 and d[1][0] < 3e-5):
            self.imu_unmatched += 1
            return
        self.stamp_errors_ms.append((stamp_ns - d[0][1]) / 1e6)

    def attitude_summary(self, latency_s: float) -> dict:
        e = sorted(self.stamp_errors_ms)
        out = {"attitude_sent": self.n_sent, "imu_matched": len(e), "imu_unmatched": self.imu_unmatched,
               "latency_ms": round(1000 * latency_s, 1), "noise_deg": round(math.degrees(self.noise_rad), 3)}
        if e:
            a = sorted(abs(x) for x in e)
            out.update({"stamp_error_median_ms": round(e[len(e) // 2], 3),
                        "stamp_error_p95_abs_ms": round(a[min(len(a) - 1, int(0.95 * len(a)))], 3),
                        "stamp_error_max_abs_ms": round(a[-1], 3)})
        return out

    def judge_landing_target(self, m: object) -> None:
        """Angle error of one LANDING_TARGET against the truth at its stamp (the image's)."""
        np = self._np
        stamp = int(m.time_usec) * 1000
        near = min(self.frames, key=lambda s: abs(s - stamp), default=None)
        if near is None or abs(near - stamp) > 1_000_000:
            return
        R_tc, t = self.frames[near]
        p = R_tc @ self.aim + t
        true_dir = p / np.linalg.norm(p)
        meas = np.array([math.tan(m.angle_x), math.tan(m.angle_y), 1.0])
        meas /= np.linalg.norm(meas)
        self.angle_errors_deg.append(math.degrees(math.acos(min(1.0, float(true_dir @ meas)))))
        R_frd = np.diag([1.0, -1.0, -1.0]) @ self.R_cam_in_base
        self.last_target = (stamp, (m.x, m.y, m.z), tuple(R_frd @ p), float(m.distance))

    def landing_summary(self) -> dict:
        """The angle errors; the last LANDING_TARGET (its distance and offset error, in body FRD); and
        ``trajectory_end``: where the pad's centre was relative to the camera at the last frame (scripted
        truth: the trajectory's own offset, not a measurement of the VPS nor a landing)."""
        e = sorted(self.angle_errors_deg)
        out: dict = {"landing_targets": len(e)}
        if e:
            out.update({"angle_error_median_deg": round(e[len(e) // 2], 4),
                        "angle_error_p95_deg": round(e[min(len(e) - 1, int(0.95 * len(e)))], 4),
                        "angle_error_max_deg": round(e[-1], 4)})
        if self.last_target is not None:
            stamp, meas, true, d = self.last_target
            out["last_target"] = {
                "distance_m": round(d, 3), "stamp_ns": stamp,
                "true_offset_m": [round(true[0], 4), round(true[1], 4)],
                "sent_offset_m": [round(meas[0], 4), round(meas[1], 4)],
                "offset_error_m": round(math.hypot(meas[0] - true[0], meas[1] - true[1]), 4)}
        if self._stamps:
            last = self._stamps[-1]
            R_tc, t = self.frames[last]
            p = (self._np.diag([1.0, -1.0, -1.0]) @ self.R_cam_in_base) @ (R_tc @ self.aim + t)
            out["trajectory_end"] = {"stamp_ns": last, "height_m": round(float(p[2]), 3),
                                "offset_m": [round(float(p[0]), 4), round(float(p[1]), 4)],
                                "offset_norm_m": round(math.hypot(p[0], p[1]), 4)}
            if self.last_target is not None:
                out["trajectory_end"]["last_target_before_s"] = round((last - self.last_target[0]) / 1e9, 3)
        return out


class VpeStats:
    """The same statistics as :func:`summarize`, accumulated one message at a time (constant memory:
    a stand-in left running for hours must not grow)."""

    def __init__(self) -> None:
        self.n = 0
        self.t_first = self.t_last = math.nan
        self.max_gap = 0.0
        self.gaps_over = 0
        self.resets = 0
        self.unknown = 0
        self.all_zero = 0
        self.last: object | None = None

    def add(self, t: float, m: object) -> None:
        if self.n:
            gap = t - self.t_last
            self.max_gap = max(self.max_gap, gap)
            self.gaps_over += gap > EKF_TIMEOUT_S
            self.resets += (m.reset_counter - self.last.reset_counter) % 256 != 0
        else:
            self.t_first = t
        self.n += 1
        self.t_last = t
        c = m.covariance
        self.unknown += math.isnan(c[0])
        self.all_zero += all(x == 0 for x in c)
        self.last = m

    def summary(self) -> dict:
        out: dict = {"vision_position_estimates": self.n}
        if not self.n:
            return out
        m = self.last
        span = self.t_last - self.t_first
        out.update({
            "rate_hz": round((self.n - 1) / span, 2) if self.n > 1 and span > 0 else 0.0,
            "max_gap_s": round(self.max_gap, 3),
            "gaps_over_300ms": int(self.gaps_over),
            "reset_counter_last": int(m.reset_counter),
            "resets": int(self.resets),
            "covariance_unknown": int(self.unknown),
            "covariance_all_zero": int(self.all_zero),
            "last_position_ned_m": [round(m.x, 3), round(m.y, 3), round(m.z, 3)],
            "last_yaw_deg": round(math.degrees(m.yaw), 2),
        })
        return out


def summarize(vpe: Sequence[tuple[float, object]]) -> dict:
    """Statistics of (arrival time, VISION_POSITION_ESTIMATE) pairs."""
    out: dict = {"vision_position_estimates": len(vpe)}
    if not vpe:
        return out
    t = [a for a, _ in vpe]
    gaps = [b - a for a, b in itertools.pairwise(t)]
    covs = [m.covariance for _, m in vpe]
    out.update({
        "rate_hz": round((len(t) - 1) / (t[-1] - t[0]), 2) if len(t) > 1 and t[-1] > t[0] else 0.0,
        "max_gap_s": round(max(gaps), 3) if gaps else 0.0,
        "gaps_over_300ms": sum(g > EKF_TIMEOUT_S for g in gaps),
        "reset_counter_last": int(vpe[-1][1].reset_counter),
        "resets": sum((b.reset_counter - a.reset_counter) % 256 != 0
                      for (_, a), (_, b) in itertools.pairwise(vpe)),
        "covariance_unknown": sum(math.isnan(c[0]) for c in covs),
        "covariance_all_zero": sum(all(x == 0 for x in c) for c in covs),
        "last_position_ned_m": [round(vpe[-1][1].x, 3), round(vpe[-1][1].y, 3), round(vpe[-1][1].z, 3)],
        "last_yaw_deg": round(math.degrees(vpe[-1][1].yaw), 2),
    })
    return out


def _parser() -> argparse.ArgumentParser:
    from rpa_sim.autopilot.peer import COPTER_MODES

    p = argparse.ArgumentParser(prog="sim_autopilot", description=__doc__.split("\n\n")[0])
    p.add_argument("--url", default="udpout:127.0.0.1:14550",
                   help="where the bridge listens (default udpout:127.0.0.1:14550, the bridge's default udpin)")
    p.add_argument("--mode", default="GUIDED_NOGPS", choices=sorted(COPTER_MODES), help="flight mode to report")
    p.add_argument("--armed", action="store_true", help="report the vehicle as armed")
    p.add_argument("--duration", type=float, default=0.0, help="seconds to run (0 = until SIGINT)")
    p.add_argument("--summary", type=Path, default=None, help="write the summary JSON here")
    g = p.add_argument_group("ground truth (ROS)")
    g.add_argument("--ground-truth", action="store_true",
                   help="read the sim camera's ground truth over ROS: stream the true attitude as "
                        "ATTITUDE_QUATERNION and judge LANDING_TARGET against it")
    g.add_argument("--camera-rpy-deg", type=float, nargs=3, default=CAMERA_DOWN_RPY_DEG,
                   help="camera optical frame in base_link, as vps_node's camera_rpy_deg")
    g.add_argument("--board-rpy-deg", type=float, nargs=3, default=(0.0, 0.0, 0.0),
                   help="board frame in map, as vps_node's board_rpy_deg")
    g.add_argument("--aim-m", type=float, nargs=3, default=(0.0, 0.0, 0.0),
                   help="the landing aim point in the target frame, as the bridge's landing_target_aim_m")
    g.add_argument("--attitude-noise-deg", type=float, default=0.0, help="1-sigma attitude noise per axis")
    g.add_argument("--attitude-bias-deg", type=float, nargs=2, default=(0.0, 0.0), help="roll, pitch bias")
    g.add_argument("--attitude-latency-s", type=float, default=0.01, help="ATTITUDE_QUATERNION sent this late")
    g.add_argument("--seed", type=int, default=0, help="noise seed")
    return p


def _run(argv: Sequence[str] | None) -> int:
    from rpa_sim.autopilot.peer import AutopilotPeer

    args = parse_cli_args(_parser(), argv)
    if args.duration < 0:
        raise UserError("--duration must be >= 0")
    if args.attitude_noise_deg < 0 or args.attitude_latency_s < 0:
        raise UserError("--attitude-noise-deg and --attitude-latency-s must be >= 0")
    stop = SignalStop()
    stats = VpeStats()
    counts = {"HEARTBEAT": 0, "SET_GPS_GLOBAL_ORIGIN": 0, "TIMESYNC": 0, "LANDING_TARGET": 0}
    truth = GroundTruth(args.camera_rpy_deg, args.board_rpy_deg, args.aim_m, args.attitude_noise_deg,
                        args.attitude_bias_deg, args.seed) if args.ground_truth else None

    def on_message(t: float, m: object) -> None:
        mtype = m.get_type()
        if mtype == "VISION_POSITION_ESTIMATE":
            stats.add(t, m)
        elif mtype in counts:
            counts[mtype] += 1
        if mtype == "LANDING_TARGET" and truth is not None:
            with ros.lock:
                truth.judge_landing_target(m)

    ros = _RosTruth(truth) if truth is not None else None
    try:
        peer = AutopilotPeer(args.url, heartbeat_rate_hz=1.0, mode=args.mode, armed=args.armed, confirm_origin=True,
                             keep=100, on_message=on_message,
                             **({} if ros is None else {"clock_ns": ros.now_ns, "attitude": ros.attitude,
                                                         "attitude_latency_s": args.attitude_latency_s}))
    except OSError as exc:
        if ros is not None:
            ros.close()
        raise UserError(f"cannot open {args.url}: {exc.strerror or exc}") from None
    print(f"sim_autopilot: ArduCopter stand-in on {args.url}, mode {args.mode}"
          + (", attitude and landing truth from the sim's ground truth" if ros else ""), flush=True)
    try:
        with peer:
            _echo_until(peer, stats, lambda: stop.requested, args.duration)
    finally:
        if ros is not None:
            ros.close()
    summary = stats.summary()
    summary["bridge_heartbeats"] = counts["HEARTBEAT"]
    summary["origin_set"] = bool(counts["SET_GPS_GLOBAL_ORIGIN"])
    summary["timesync_requests"] = counts["TIMESYNC"]
    if truth is not None:
        summary["landing"] = truth.landing_summary()
        summary["attitude"] = truth.attitude_summary(args.attitude_latency_s)
    print("sim_autopilot: " + json.dumps(summary), flush=True)
    if args.summary:
        args.summary.write_text(json.dumps(summary, indent=2))
    return 0


class _RosTruth:
    """The ROS side of ``--ground-truth``: the camera's ground truth into :class:`GroundTruth`, and the
    node clock (``use_sim_time`` as the flight sets it) as the stand-in's boot clock."""

    def __init__(self, truth: GroundTruth) -> None:
        import threading

        import rclpy
        from geometry_msgs.msg import PoseStamped
        from rclpy.executors import SingleThreadedExecutor
        from rpa_common.qos import RELIABLE_QOS
        from rpa_common.rotations import (
            matrix_from_quaternion,
            orientation_enu_to_ned,
            quat_wxyz_from_xyzw,
            quaternion_from_matrix,
        )
        from rpa_common.stamps import header_stamp_ns
        from sensor_msgs.msg import Imu

        from rpa_common import names

        self.truth = truth
        self.lock = threading.Lock()
        self._ctx = rclpy.Context()
        rclpy.init(context=self._ctx)
        self.node = rclpy.create_node("sim_autopilot", context=self._ctx)

        def on_gt(m: PoseStamped) -> None:
            o, p = m.pose.orientation, m.pose.position
            with self.lock:
                truth.add_frame(header_stamp_ns(m), matrix_from_quaternion((o.x, o.y, o.z, o.w)), (p.x, p.y, p.z))

        self.node.create_subscription(PoseStamped, names.CAMERA_GROUND_TRUTH, on_gt, RELIABLE_QOS)

        def on_imu(m: Imu) -> None:
            o = m.orientation
            q = quat_wxyz_from_xyzw(quaternion_from_matrix(orientation_enu_to_ned(
                matrix_from_quaternion((o.x, o.y, o.z, o.w)))))
            with self.lock:
                truth.imu_received(header_stamp_ns(m), q)

        self.node.create_subscription(Imu, names.AUTOPILOT_IMU, on_imu, RELIABLE_QOS)
        self._executor = SingleThreadedExecutor(context=self._ctx)
        self._executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, name="sim-autopilot-ros", daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        import contextlib

        with contextlib.suppress(Exception):  # the context shut down under it
            self._executor.spin()

    def now_ns(self) -> int:
        return self.node.get_clock().now().nanoseconds

    def attitude(self, t_ns: int):
        with self.lock:
            a = self.truth.attitude(t_ns)
            if a is not None:
                self.truth.attitude_sent(t_ns, a[0])
            return a

    def close(self) -> None:
        import rclpy

        self._executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self._ctx)
        self._thread.join(2.0)


def _echo_until(peer: object, stats: VpeStats, stopped: Callable[[], bool], duration_s: float) -> None:
    """Echo the newest VISION_POSITION_ESTIMATE as LOCAL_POSITION_NED at 5 Hz until stopped or ``duration_s``."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink2

    t0 = boot = next_echo = time.monotonic()
    while not stopped() and not (duration_s and time.monotonic() - t0 >= duration_s):
        time.sleep(0.02)
        if time.monotonic() >= next_echo:
            next_echo += 0.2
            m = stats.last
            if m is not None:
                peer.send(mavlink2.MAVLink_local_position_ned_message(
                    time_boot_ms=int((time.monotonic() - boot) * 1000) & 0xFFFFFFFF,
                    x=m.x, y=m.y, z=m.z, vx=0.0, vy=0.0, vz=0.0))


def main(argv: Sequence[str] | None = None) -> int:
    return cli_main(_run, argv, prog="sim_autopilot")


if __name__ == "__main__":
    raise SystemExit(main())
