"""The main job: a simulated flight, with no camera or autopilot attached.

``./rpa sim`` (or ``ros2 run rpa_sim sim_flight``; ``rpa_vision_bringup sim_flight`` is an alias) starts, each in its
own process as on the aircraft:

- ``camera_node`` with the synthetic camera (``source:=sim``, 1280x720, 30 fps): a
  downward camera over a chessboard landing pad, hovering with a small wobble,
  with optical blur, sensor noise and JPEG artefacts of a Wi-Fi drone camera
  (``--ideal`` turns them off); it also publishes the ground truth (the
  motion-capture reference);
- ``vps_node``: the chessboard pose, target-in-camera and vehicle-in-map;
- ``bridge_node`` (``mavlink_bridge``): VISION_POSITION_ESTIMATE over MAVLink 2 to
- ``sim_autopilot``: a pymavlink ArduCopter stand-in in GUIDED_NOGPS. It reads the camera's
  ground truth, streams the true attitude (``--attitude-noise-deg``, ``--attitude-latency-s``) as
  ATTITUDE_QUATERNION for the bridge's ``autopilot/imu``, and judges the bridge's LANDING_TARGET
  (on in every simulated flight) against the truth: the flight prints the attitude stamps' error
  against the samples' true instants, the landing-target angle error, and where the scripted
  trajectory ended (the trajectory's own offset, not a measurement);
- ``recorder``: a rosbag2 (MCAP) bag of the poses, status, ground truth and
  autopilot feedback;
- ``flight_monitor``: a consumer that measures what arrives over the image topic.

It runs for ``--duration`` seconds from the first received frame (the sim camera
needs a few seconds to set up its renderer), stops everything with SIGINT, then
analyses the bag (``analyze_flight``) and prints: the image rate and latency
between processes, the VPS accuracy against ground truth, and what the autopilot
received. ``--profile camera`` runs only the camera and the monitor.

Timing (``--timing``): ``sim_time`` (the default) renders every tick and stamps it with
the simulation clock; the camera publishes ``/clock`` and every other node runs with
``use_sim_time``, so when a loaded machine cannot render in real time the flight simply
runs slower than wall time and nothing is lost to staleness (on an idle machine the sim
clock keeps up with wall time and the two agree). ``realtime`` stamps with wall time and
drops the ticks it cannot render in time, as a real camera would.

The verdict lists what it judged, each with its threshold:

- ``image rate``: frames per second of stream time (header stamps) at the monitor, >=
  ``--min-rate`` x ``--fps``; with ``realtime`` timing, the wall-clock rate after the first
  second (start-up stalls are reported, not judged). The real-time factor is reported;
- ``processes``: every process ran to the end and stopped with exit code 0 (a child that
  dies fails the flight, and the tail of its log is printed);
- full profile only: ``VPS``: a pose on >= 90 % of the frames it processed, and ``autopilot``:
  VISION_POSITION_ESTIMATE received.

``--autopilot sitl`` flies ArduPilot's real ArduCopter SITL instead of the stand-in, GPS off, in a closed
loop through the camera, one ``--scenario`` at a time, judged on SITL's own truth (:mod:`rpa_sim.sitl.flight`,
docs/ardupilot.md).

Exit code 0 when every judged check passes, 1 otherwise, 2 for a usage error.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

from rpa_common.cli import cli_main
from rpa_common.errors import UserError
from rpa_common.stamps import header_stamp_s

from rpa_camera.target import TARGET_TYPES
from rpa_common import names
from rpa_sim.camera_source import TRAJECTORIES
from rpa_sim.sitl.scenarios import SCENARIOS
from rpa_vision_bringup.runner import ProcessSpec, Runner

STARTUP_TIMEOUT_S = 40.0  # until the first frame arrives
MIN_REALTIME_FACTOR = 0.2  # on simulated time, give up (and judge what arrived) below this
MIN_DETECTION_RATE = 0.9   # of the frames the VPS processed
LOG_TAIL_LINES = 15        # of a child that died
# the pad the sim renders and the VPS looks for, as the parameters both nodes share
BOARD = {"board_inner_cols": 9, "board_inner_rows": 6, "board_square_size_m": 0.04}
WIFI_CAMERA = {"sim_blur_sigma_px": 0.8, "sim_noise_sigma_dn": 2.0, "sim_jpeg_quality": 80}  # a cheap streamed camera


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="sim_flight", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--profile", choices=("full", "camera"), default="full",
                   help="full: camera, VPS, bridge, autopilot, recorder, monitor (default); camera: camera + monitor")
    p.add_argument("--duration", type=float, default=10.0, help="seconds of flight (default 10)")
    p.add_argument("--fps", type=float, default=30.0, help="camera rate (default 30)")
    p.add_argument("--width", type=int, default=None, help="render width (default 1280; 640 with --autopilot sitl)")
    p.add_argument("--height", type=int, default=None, help="render height (default 720; 480 with --autopilot sitl)")
    p.add_argument("--target", default=None, choices=TARGET_TYPES,
                   help="the pad: chessboard (9x6 inner corners, 40 mm squares; the default) or charuco (the "
                        "1.02 m nested ChArUco pad, seen to touchdown; the default for --trajectory landing, "
                        "where a chessboard overflows the frame below about 1 m)")
    p.add_argument("--trajectory", default="hover", choices=[t for t in TRAJECTORIES if t != "sitl"],
                   help="sim camera trajectory (default hover)")
    p.add_argument("--distance", type=float, default=0.0,
                   help="camera height above the pad in m (default: where the pad spans half the image)")
    p.add_argument("--ideal", action="store_true",
                   help="render without optical blur, sensor noise and JPEG artefacts (default: a Wi-Fi drone camera)")
    p.add_argument("--bag", type=Path, default=None, help="keep the recorded bag here (default: a temp folder); it "
                   "holds the camera's images too (see --bag-images), so it replays: camera_node source:=bag://DIR")
    p.add_argument("--bag-images", action=argparse.BooleanOptionalAction, default=True,
                   help="with --bag, record camera/image_raw/compressed (the camera's JPEG) beside camera_info "
                        "(default; --no-bag-images: poses, status and truth only)")
    p.add_argument("--summary", type=Path, default=None, help="write the summary JSON here")
    p.add_argument("--timing", choices=("sim_time", "realtime"), default="sim_time",
                   help="sim_time: every tick rendered, /clock, use_sim_time everywhere (default); "
                        "realtime: wall-clock stamps, ticks that cannot be rendered in time are dropped")
    p.add_argument("--min-rate", type=float, default=0.95,
                   help="exit code 0 needs the image rate >= this fraction of --fps (default 0.95)")
    p.add_argument("--attitude-noise-deg", type=float, default=0.5,
                   help="1-sigma noise of the attitude the stand-in autopilot sends (default 0.5)")
    p.add_argument("--attitude-latency-s", type=float, default=0.01,
                   help="the stand-in autopilot sends each attitude sample this late (default 0.01)")
    p.add_argument("--verbose", action="store_true",
                   help="show every node's log lines, and the VPS latency per detector path")
    sitl = p.add_argument_group("flying ArduPilot's ArduCopter SITL (docs/ardupilot.md)")
    sitl.add_argument("--autopilot", choices=("stand-in", "sitl"), default="stand-in",
                      help="stand-in: the suite's own sim_autopilot (default); sitl: ArduCopter SITL, GPS off, in a "
                           "closed loop through the camera (real time; --duration, --trajectory and --timing do not "
                           "apply: the scenario flies the vehicle)")
    sitl.add_argument("--scenario", choices=SCENARIOS, default="hover",
                      help="with --autopilot sitl: smoke (hover 10 s), hover (60 s at 1.5 m), land (from 3 m, 0.5 m "
                           "off, precision landing), camera_loss (3 s covered), fast (1 m/s square); default hover")
    sitl.add_argument("--vision", choices=("camera", "vicon"), default="camera",
                      help="with --autopilot sitl: camera (the VPS chain, default) or vicon (SITL's own ideal "
                           "simulated motion capture: the baseline)")
    sitl.add_argument("--sitl-binary", default=None,
                      help="the arducopter SITL binary (default $RPA_SITL_BINARY, else ../shared/sitl/arducopter)")
    sitl.add_argument("--hold", type=float, default=None, help="with --scenario hover or smoke: seconds to hold")
    return p


def _resolve_defaults(args: argparse.Namespace) -> argparse.Namespace:
    """The pad a trajectory needs when --target is not given."""
    if args.target is None:
        args.target = "charuco" if args.trajectory == "landing" else "chessboard"
    return args


def plan(args: argparse.Namespace, work: Path) -> list[ProcessSpec]:
    args = _resolve_defaults(args)
    camera = ProcessSpec("camera", "rpa_camera", "camera_node", params={
        "source": "sim", "fps": args.fps, "width": args.width, "height": args.height, "encoding": "bgr8",
        "sim_trajectory": args.trajectory, "sim_distance_m": args.distance,
        # a descent spans the whole flight, so a landing reaches 0.15 m whatever --duration is
        **({"sim_period_s": args.duration} if args.trajectory == "landing" else {}),
        **BOARD, "target_type": args.target, "sim_timing": args.timing, **({} if args.ideal else WIFI_CAMERA)})
    # The camera is the clock on simulated time; every other ROS node follows /clock.
    clock = {"use_sim_time": True} if args.timing == "sim_time" else {}
    monitor = ProcessSpec("flight_monitor", "rpa_vision_bringup", "flight_monitor", params={
        "expected_fps": args.fps, "summary_path": str(work / "monitor.json"), "duration_s": args.duration, **clock})
    if args.profile == "camera":
        return [monitor, camera]
    from rpa_common.testing import free_port

    port = free_port()
    vps = ProcessSpec("vps_node", "rpa_vps", "vps_node", params={
        **BOARD, "target_type": args.target, **clock,
        # the sim's camera_info is the renderer's own camera, an exact model: no calibration uncertainty
        # (a real camera's comes from calibrate_camera's report, vps_node's calibration_report)
        "cov_focal_sigma_rel": 0.0, "cov_principal_sigma_px": 0.0})
    aim, size = _pad_aim_and_size(args.target)
    bridge = ProcessSpec("mavlink_bridge", "rpa_mavlink_bridge", "bridge_node", params={
        "url": f"udpin:127.0.0.1:{port}", "set_origin": True, "pose_publisher_node": "vps_node",
        "origin_latitude_deg": 47.3977, "origin_longitude_deg": 8.5456, "origin_altitude_m": 488.0,
        # precision landing: LANDING_TARGET for the pad's centre, on every flight (the autopilot judges it)
        "landing_target": True, "landing_target_aim_m": aim, "landing_target_size_m": size, **clock})
    autopilot = autopilot_process(args, work, port, aim, clock)
    recorder = ProcessSpec("recorder", "rpa_vision_bringup", "recorder", params={
        "output": str(args.bag or work / "bag"),
        "topics": [names.CAMERA_INFO, names.CAMERA_GROUND_TRUTH, names.VPS_TARGET_POSE,
                   names.VPS_TARGET_POSE_COV, names.VPS_VEHICLE_POSE, names.VPS_VEHICLE_POSE_COV, names.VPS_STATUS,
                   names.AUTOPILOT_STATE, names.AUTOPILOT_LOCAL_POSITION, names.AUTOPILOT_IMU,
                   names.DIAGNOSTICS,
                   # a kept bag replays (camera_node source:=bag://): its images, as JPEG (camera_node encodes
                   # only while subscribed, so a flight without --bag pays nothing for it)
                   *([names.CAMERA_IMAGE_COMPRESSED] if args.bag and args.bag_images else [])], **clock})
    # Consumers first, so that nothing the camera publishes goes unseen.
    return [monitor, recorder, autopilot, bridge, vps, camera]


def autopilot_process(args: argparse.Namespace, work: Path, port: int, aim: Sequence[float],
                      clock: dict) -> ProcessSpec:
    """The autopilot's process, chosen here and only here: it talks MAVLink to the bridge on ``port``
    (udpin there) and writes ``work/autopilot.json``. Today it is the stand-in, ``rpa_sim sim_autopilot``;
    it reads the camera's ground truth: the true attitude it streams, and the truth each LANDING_TARGET is
    judged against."""
    return ProcessSpec("sim_autopilot", "rpa_sim", "sim_autopilot", args=[
        "--url", f"udpout:127.0.0.1:{port}", "--mode", "GUIDED_NOGPS", "--armed",
        "--summary", str(work / "autopilot.json"), "--ground-truth", "--aim-m", *map(str, aim),
        "--attitude-noise-deg", str(args.attitude_noise_deg), "--attitude-latency-s", str(args.attitude_latency_s)],
        params=clock)


def _pad_aim_and_size(target_type: str = "chessboard") -> tuple[list[float], list[float]]:
    """The pad's centre in its target frame (the landing aim point) and its printed size (m)."""
    from rpa_camera.target import target_from_params

    board = target_from_params({**BOARD, "target_type": target_type})
    return [float(v) for v in board.center], [float(v) for v in board.size_m]


def _check_args(args: argparse.Namespace) -> argparse.Namespace:
    """The defaults that depend on other options, and one readable line for a bad value."""
    small = args.autopilot == "sitl"
    args.width = args.width if args.width is not None else (640 if small else 1280)
    args.height = args.height if args.height is not None else (480 if small else 720)
    if args.hold is not None and args.hold <= 0:
        raise UserError("--hold must be positive")
    if args.duration <= 0 or args.fps <= 0 or args.width <= 0 or args.height <= 0 or args.distance < 0:
        raise UserError("--duration, --fps, --width and --height must be positive (--distance >= 0)")
    if args.attitude_noise_deg < 0 or args.attitude_latency_s < 0:
        raise UserError("--attitude-noise-deg and --attitude-latency-s must be >= 0")
    if not 0.0 <= args.min_rate <= 1.0:
        raise UserError("--min-rate must be between 0 and 1")
    if args.bag is not None and args.bag.exists():
        raise UserError(f"--bag {args.bag} already exists")
    return args


def _run(argv: Sequence[str] | None) -> int:
    args = _check_args(build_parser().parse_args(argv))
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    if "ROS_DOMAIN_ID" not in os.environ:
        # A simulated flight must not mix with another one (or a real aircraft) on this host.
        os.environ["ROS_DOMAIN_ID"] = str(random.randint(150, 230))
    if args.autopilot == "sitl":
        return _run_sitl(args)
    work = Path(tempfile.mkdtemp(prefix="rpa_sim_"))
    specs = plan(args, work)
    names = " -> ".join(s.name for s in reversed(specs) if s.name != "flight_monitor")
    print(f"sim_flight ({args.profile}): sim camera {args.width}x{args.height} @ {args.fps:g} fps, "
          f"{args.duration:g} s; processes: {names}, flight_monitor; ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']}",
          flush=True)
    quiet = () if args.verbose else tuple(s.name for s in specs if s.name != "flight_monitor")
    wall_limit_s = STARTUP_TIMEOUT_S + args.duration / (MIN_REALTIME_FACTOR if args.timing == "sim_time" else 1.0)
    with Runner(quiet=quiet) as run:
        for spec in specs:
            if spec.name == "camera" and args.profile == "full":
                _wait_until_ready(run)
            run.start(spec)
            time.sleep(0.3)
        early = run.wait_any(wall_limit_s)
        codes = run.stop()
    verdict = Verdict()
    died = {n: c for n, c in early if not (n == "flight_monitor" and c == 0)}
    # A process stopped by our SIGINT before it could install its handler (still starting) shows -2.
    died.update({n: c for n, c in codes.items() if c not in (0, -signal.SIGINT) and n not in died})
    for name, code in died.items():
        when = "exited early" if name in dict(early) else "stopped"
        tail = "\n".join(f"  [{name}] {x}" for x in run.captured.get(name, [])[-LOG_TAIL_LINES:])
        print(f"sim_flight: {name} {when} with exit code {code}; the end of its log:\n{tail}", file=sys.stderr)
    verdict.judge("processes", not died, "every process ran and stopped with exit code 0" if not died else
                  "failed: " + ", ".join(f"{n} (exit {c})" for n, c in died.items()))
    mon_json = work / "monitor.json"
    if not mon_json.exists():
        print(f"sim_flight: the monitor wrote no summary (exit codes {codes})", file=sys.stderr)
        verdict.print()
        return 1
    summary: dict = {"profile": args.profile, "requested_fps": args.fps, "timing": args.timing,
                     "image": json.loads(mon_json.read_text())}
    img = summary["image"]
    _judge_image_rate(args, img, verdict)
    if args.profile == "full":
        _report_full(args, work, summary, verdict)
    summary["verdict"] = verdict.checks
    verdict.print()
    if args.summary:
        args.summary.write_text(json.dumps(summary, indent=2))
    return 0 if verdict.ok else 1


def _run_sitl(args: argparse.Namespace) -> int:
    """``--autopilot sitl``: the scenario on ArduCopter SITL (:mod:`rpa_sim.sitl.flight`), judged on its truth."""
    from rpa_sim.sitl import flight

    args.timing = "realtime"  # SITL flies on the wall clock; so does the camera
    verdict = Verdict()
    aim, size = _pad_aim_and_size(flight.PAD)
    summary = flight.run(args, BOARD, aim, size, {} if args.ideal else WIFI_CAMERA, verdict)
    if summary.get("image"):
        _judge_image_rate(args, summary["image"], verdict)
    summary["verdict"] = verdict.checks
    verdict.print()
    if args.summary:
        args.summary.write_text(json.dumps(summary, indent=2, default=str))
    return 0 if verdict.ok else 1


class Verdict:
    """The checks a flight is judged on, each with what was measured against what."""

    def __init__(self) -> None:
        self.checks: list[dict] = []

    def judge(self, name: str, passed: bool, detail: str) -> None:
        self.checks.append({"check": name, "passed": bool(passed), "detail": detail})

    @property
    def ok(self) -> bool:
        return all(c["passed"] for c in self.checks)

    def print(self) -> None:
        print(f"sim_flight: verdict {'PASS' if self.ok else 'FAIL'}:")
        for c in self.checks:
            print(f"  {'PASS' if c['passed'] else 'FAIL'}  {c['check']}: {c['detail']}")


def _judge_image_rate(args: argparse.Namespace, img: dict, verdict: Verdict) -> None:
    need = args.min_rate * args.fps
    rtf = img.get("realtime_factor", float("nan"))
    sim = args.timing == "sim_time"
    lat = "latency" if not sim else "latency (the sim clock's lag removed)"
    print(f"\nsim_flight: camera -> flight_monitor: received {img['frames']} frames, {img['stream_rate_hz']:.2f} per "
          f"second of stream time, {img['rate_hz']:.2f} per wall second ({img['steady_rate_hz']:.2f} after the first "
          f"second; requested {args.fps:g}), real-time factor {rtf:.2f}, missing {img['missing']}, {lat} median "
          f"{img['latency_median_ms']:.1f} ms / p95 {img['latency_p95_ms']:.1f} ms")
    if sim:
        verdict.judge("image rate", img["stream_rate_hz"] >= need,
                      f"{img['stream_rate_hz']:.2f} frames per simulated second >= {need:.2f} (min-rate "
                      f"{args.min_rate:g} x {args.fps:g}); the simulation ran at {rtf:.2f}x real time (not judged)")
    else:
        verdict.judge("image rate", img["steady_rate_hz"] >= need,
                      f"{img['steady_rate_hz']:.2f} fps on the wall clock after the first second >= {need:.2f} "
                      f"(min-rate {args.min_rate:g} x {args.fps:g})")


def _wait_until_ready(run: Runner, timeout_s: float = 15.0) -> None:
    """Start the camera only once the chain is up, as the ROS graph shows it (not log text): the
    recorder subscribes to the VPS output (so no early pose goes unrecorded) and the bridge
    reports an autopilot connected with its heartbeat's content (so the poses reach it)."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rpa_common.qos import RELIABLE_QOS

    from rpa_interfaces.msg import AutopilotState

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("sim_flight_readiness", context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    connected: list[bool] = []
    node.create_subscription(AutopilotState, names.AUTOPILOT_STATE,
                             lambda m: connected.append(bool(m.connected and m.system_id)), RELIABLE_QOS)

    def recorded(topic: str) -> bool:
        return any(i.node_name == "recorder" for i in node.get_subscriptions_info_by_topic(topic))

    missing: list[str] = []
    try:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
            missing = [what for what, ok in (
                (f"the recorder on {names.VPS_TARGET_POSE}", recorded(names.resolve(names.VPS_TARGET_POSE))),
                (f"the recorder on {names.VPS_STATUS}", recorded(names.resolve(names.VPS_STATUS))),
                ("an autopilot at the bridge", any(connected))) if not ok]
            if not missing:
                return
            if any(code is not None for _, code in run.failed()):
                return  # a child died: the flight reports it
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
    print(f"sim_flight: the chain was not ready after {timeout_s:g} s (no {', no '.join(missing)}); "
          "starting the camera anyway", flush=True)


def report_vps(bag: Path, summary: dict, verbose: bool = False) -> list:
    """The VPS lines from the bag: frames processed, detection, latency p50/p95 (per detector path with
    ``verbose``) and the target-in-camera error against the sim's ground truth; fills ``summary['vps_track']``
    and ``summary['vps']``; the recorded target poses."""
    from rpa_vision_bringup import analysis as an
    from rpa_vision_bringup.recording import read_bag

    est, ref, status = [], [], []
    for m in read_bag(bag, [an.VPS_POSE, an.GROUND_TRUTH, an.VPS_STATUS]):
        (est if m.topic == an.VPS_POSE else ref if m.topic == an.GROUND_TRUTH else status).append(m.msg)
    if ref:
        # The recorder discovers the camera's topics only once the camera runs, so the first frames
        # may have no ground truth in the bag: judge the VPS over the window the reference covers.
        t0, t1 = min(map(header_stamp_s, ref)), max(map(header_stamp_s, ref))
        status = [s for s in status if t0 - 1e-3 <= header_stamp_s(s) <= t1 + 1e-3]
    if status:
        summary["vps_track"] = trk = an.track_summary(status)
        print(f"sim_flight: VPS: processed {trk['processed_frames']}/{len(ref)} frames (skipping stale ones), "
              f"pose in {trk['detected']} ({100 * trk['detection_rate']:.1f} %), resets {trk['resets']}, "
              f"latency p50 {trk['latency_median_ms']:.1f} ms / p95 {trk['latency_p95_ms']:.1f} ms")
        if verbose:
            _report_latency_by_path(trk["latency_by_path"])
    if est and ref:
        acc = an.accuracy(an.PoseSeries.from_msgs(est), an.PoseSeries.from_msgs(ref)).summary()
        summary["vps"] = acc
        print(f"sim_flight: VPS: {acc['matched']}/{acc['reference_frames']} frames with a pose, target-in-camera "
              f"error mean {100 * acc['position_error_mean_m']:.2f} cm ({acc['percent_of_range_mean']:.2f} % of "
              f"range), max {100 * acc['position_error_max_m']:.2f} cm, rotation {acc['rotation_error_mean_deg']:.2f}"
              f" deg")
    else:
        print(f"sim_flight: VPS: no poses to compare ({len(est)} estimates, {len(ref)} ground-truth frames)")
    return est


def _report_full(args: argparse.Namespace, work: Path, summary: dict, verdict: Verdict) -> None:

    ap_json = work / "autopilot.json"
    ap = json.loads(ap_json.read_text()) if ap_json.exists() else {}
    summary["autopilot"] = ap
    bag = args.bag or work / "bag"
    est = report_vps(bag, summary, args.verbose)
    if ap.get("vision_position_estimates"):
        print(f"sim_flight: autopilot: {ap['vision_position_estimates']} VISION_POSITION_ESTIMATE at "
              f"{ap['rate_hz']:.1f} Hz, {ap['gaps_over_300ms']} gaps > 300 ms, resets {ap['resets']}, "
              f"zero covariances {ap['covariance_all_zero']}, origin set {ap.get('origin_set')}, "
              f"last NED {ap['last_position_ned_m']} m, yaw {ap['last_yaw_deg']} deg")
    else:
        print("sim_flight: autopilot: received no VISION_POSITION_ESTIMATE")
    _report_attitude(ap.get("attitude"))
    _report_landing(ap.get("landing"))
    print(f"sim_flight: bag: {bag}  (analyse again: ./rpa run rpa_vision_bringup analyze_flight {bag})")
    trk = summary.get("vps_track")
    if trk:
        verdict.judge("VPS", trk["processed_frames"] > 0 and trk["detection_rate"] >= MIN_DETECTION_RATE,
                      f"a pose on {100 * trk['detection_rate']:.1f} % of the {trk['processed_frames']} frames it "
                      f"processed >= {100 * MIN_DETECTION_RATE:.0f} %")
    else:
        verdict.judge("VPS", False, "no vps/status recorded")
    n = ap.get("vision_position_estimates", 0)
    verdict.judge("autopilot", bool(n) and bool(est),
                  f"{n} VISION_POSITION_ESTIMATE received ({len(est)} VPS poses recorded)")


def _report_latency_by_path(by_path: dict) -> None:
    """``--verbose``: vps_node's latency (vps/status, image receipt to publication) per detector path."""
    parts = [f"{path} {v['frames']} frames, p50 {v['latency_median_ms']:.1f} / p95 {v['latency_p95_ms']:.1f} ms"
             for path, v in sorted(by_path.items(), key=lambda kv: -kv[1]["frames"])]
    print(f"sim_flight: VPS latency by detector path: {'; '.join(parts) or 'no frames'}")


def _report_attitude(att: dict | None) -> None:
    """The autopilot/imu line: its stamps (TIMESYNC) against the true instants of the samples."""
    if not att or not att.get("attitude_sent"):
        print("sim_flight: attitude: no ATTITUDE_QUATERNION sent")
        return
    line = (f"sim_flight: attitude: {att['attitude_sent']} ATTITUDE_QUATERNION sent {att['latency_ms']:g} ms late "
            f"with {att['noise_deg']:g} deg noise; {att['imu_matched']} on autopilot/imu")
    if att.get("imu_matched"):
        line += (f", stamp minus the true instant median {att['stamp_error_median_ms']:.2f} ms, p95 |error| "
                 f"{att['stamp_error_p95_abs_ms']:.2f} ms (stamped on arrival: {att['latency_ms']:g} ms or more)")
    print(line)


def _report_landing(lnd: dict | None) -> None:
    """The precision-landing line: LANDING_TARGET's angle error against the truth at each image's stamp,
    the last LANDING_TARGET (how far from the pad, its offset error), and where the scripted trajectory
    ended (the pad's centre relative to the camera at the last frame, body FRD, from the truth: the
    trajectory's own offset, not a measurement of the VPS nor a landing; a real touchdown needs a flown
    vehicle, SITL)."""
    if not lnd or not lnd.get("landing_targets"):
        print("sim_flight: landing target: no LANDING_TARGET judged")
        return
    line = (f"sim_flight: landing target: {lnd['landing_targets']} LANDING_TARGET, angle error vs truth median "
            f"{lnd['angle_error_median_deg']:.4f} deg, p95 {lnd['angle_error_p95_deg']:.4f} deg, max "
            f"{lnd['angle_error_max_deg']:.4f} deg")
    last, td = lnd.get("last_target"), lnd.get("trajectory_end")
    if last:
        line += (f"; the last one {last['distance_m']:.2f} m from the pad, its offset off by "
                 f"{100 * last['offset_error_m']:.2f} cm")
    if td:
        tx, ty = td["offset_m"]
        line += (f"; the scripted trajectory ended {td['height_m']:.2f} m above the pad, "
                 f"{100 * td['offset_norm_m']:.1f} cm off its centre (forward {100 * tx:.1f}, right {100 * ty:.1f} cm; "
                 "the trajectory's own, not measured)")
        if td.get("last_target_before_s", 0) > 0.2:
            line += f", with no LANDING_TARGET for the last {td['last_target_before_s']:.2f} s"
    print(line)


def main(argv: Sequence[str] | None = None) -> int:
    return cli_main(_run, argv, prog="sim_flight")


if __name__ == "__main__":
    raise SystemExit(main())
