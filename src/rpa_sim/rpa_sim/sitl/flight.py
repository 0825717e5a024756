"""``./rpa sim --autopilot sitl``: the production chain flying ArduPilot's real ArduCopter SITL (sim only).

The world: ArduCopter SITL (:class:`~rpa_sim.sitl.runner.SitlProcess`, GPS off, EKF3 on external
navigation, precision landing on ``PLND_TYPE 1``) flies a simulated quad over the 1.02 m ChArUco pad,
which lies at SITL's home with its axes east/north, :data:`PAD_BELOW_REST_M` below the vehicle's
resting point (the camera's height on its landing gear). The sim camera renders the pad from the
vehicle's true pose (``SIM_STATE`` on SITL's SERIAL1), as a downward camera on base_link sees it.

The aircraft: ``camera_node`` (source sim) -> ``vps_node`` (attitude aiding from the bridge's
``autopilot/imu``) -> ``bridge_node`` on SITL's SERIAL2 (TELEM2), with the origin and home set, as on the
aircraft. Nothing in them knows it is SITL. A recorder keeps the bag; a pilot on SERIAL0 flies the
scenario (:mod:`rpa_sim.sitl.scenarios`) as a ground station would, and judges it on SITL's truth.

``--vision vicon`` flies the same scenario on SITL's own simulated motion capture instead of the
camera chain (ArduPilot's VisionPosition autotest): ideal external navigation, the bench's baseline.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import threading
import time
from pathlib import Path

from rpa_common import names

PAD_BELOW_REST_M = 0.15
"""The pad's plane below base_link when the vehicle rests on it (the camera's height on its gear)."""
SITL_SIZE = (640, 480)
PAD = "charuco"


def pad_origin() -> tuple[float, float, float]:
    """The pad centre's point where the vehicle rests (map's origin): SITL's home, lat, lon, alt AMSL."""
    from rpa_sim.sitl.runner import DEFAULT_HOME

    return DEFAULT_HOME[0], DEFAULT_HOME[1], DEFAULT_HOME[2]


def plan(args: argparse.Namespace, work: Path, sitl: object, board: dict, aim: list, size: list,
         effects: dict) -> list:
    """The aircraft's processes for a SITL flight (see the module doc)."""
    from rpa_vision_bringup.runner import ProcessSpec

    origin = list(pad_origin())
    pad_xyz = [0.0, 0.0, -PAD_BELOW_REST_M]
    camera = ProcessSpec("camera", "rpa_camera", "camera_node", params={
        "source": "sim", "fps": args.fps, "width": args.width, "height": args.height, "encoding": "bgr8",
        # one sample per pixel: with the Wi-Fi camera's effects a 640x480 frame renders in ~10 ms on an idle core,
        # so the camera keeps 30 fps beside SITL and the chain on two cores
        "sim_trajectory": "sitl", "sim_timing": "realtime", "sim_supersampling": 1, **board, "target_type": PAD,
        "sim_sitl_url": sitl.url("camera"), "sim_sitl_origin": origin, "sim_sitl_pad_xyz_m": pad_xyz, **effects})
    monitor = ProcessSpec("flight_monitor", "rpa_vision_bringup", "flight_monitor", params={
        "expected_fps": args.fps, "summary_path": str(work / "monitor.json"), "duration_s": 1e6})
    vps = ProcessSpec("vps_node", "rpa_vps", "vps_node", params={
        **board, "target_type": PAD, "board_xyz_m": pad_xyz,
        # the sim's camera_info is the renderer's own camera, an exact model: no calibration uncertainty
        # (a real camera's comes from calibrate_camera's report, vps_node's calibration_report)
        "cov_focal_sigma_rel": 0.0, "cov_principal_sigma_px": 0.0})
    bridge = ProcessSpec("mavlink_bridge", "rpa_mavlink_bridge", "bridge_node", params={
        "url": sitl.url("bridge"), "set_origin": True, "pose_publisher_node": "vps_node",
        "origin_latitude_deg": origin[0], "origin_longitude_deg": origin[1], "origin_altitude_m": origin[2],
        "landing_target": True, "landing_target_aim_m": aim, "landing_target_size_m": size})
    recorder = ProcessSpec("recorder", "rpa_vision_bringup", "recorder", params={
        "output": str(args.bag or work / "bag"),
        "topics": [names.CAMERA_INFO, names.CAMERA_GROUND_TRUTH, names.VPS_TARGET_POSE, names.VPS_TARGET_POSE_COV,
                   names.VPS_VEHICLE_POSE, names.VPS_VEHICLE_POSE_COV, names.VPS_STATUS, names.AUTOPILOT_STATE,
                   names.AUTOPILOT_LOCAL_POSITION, names.AUTOPILOT_EKF_STATUS, names.AUTOPILOT_IMU,
                   names.AUTOPILOT_STATUSTEXT, names.DIAGNOSTICS]})
    return [monitor, recorder, bridge, vps, camera]


class RosSide:
    """The flight's own small ROS node (in a thread): the bridge's health and the camera's cover."""

    def __init__(self) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rpa_common.testing import DiagnosticsWatch

        self._rclpy = rclpy
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node("sim_flight_sitl", context=self.ctx)
        self.bridge = DiagnosticsWatch(self.node, "mavlink_bridge")
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while self.ctx.ok():
            try:
                self.executor.spin_once(timeout_sec=0.1)
            except Exception:  # shutdown race: the context went away under spin_once
                return

    def bridge_health(self) -> str:
        """The bridge's /diagnostics level by name (OK, WARN, ERROR, STALE; ? before the first)."""
        level = self.bridge.level
        if isinstance(level, bytes):  # diagnostic_msgs' byte field arrives as bytes
            level = level[0]
        return {0: "OK", 1: "WARN", 2: "ERROR", 3: "STALE"}.get(level, "?")

    def cover_camera(self, covered: bool) -> None:
        from rpa_common.testing import set_parameters

        res = set_parameters(self.node, "/camera", {"sim_lens_covered": covered}, timeout_s=5.0)
        if not all(r.successful for r in res):
            raise RuntimeError(f"camera refused sim_lens_covered:={covered}: {[r.reason for r in res]}")

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self._rclpy.shutdown(context=self.ctx)
        self._thread.join(2.0)


def run(args: argparse.Namespace, board: dict, aim: list, size: list, effects: dict, verdict: object) -> dict:
    """Fly ``args.scenario`` (see the module doc); the summary (figures and the scenario's checks go
    into ``verdict``)."""
    from rpa_sim.sitl.pilot import Pilot
    from rpa_sim.sitl.runner import SitlProcess, find_binary
    from rpa_sim.sitl.scenarios import run_scenario

    binary = find_binary(args.sitl_binary)
    work = Path(tempfile.mkdtemp(prefix="rpa_sim_sitl_"))
    vicon = args.vision == "vicon"
    summary: dict = {"autopilot": "sitl", "scenario": args.scenario, "vision": args.vision, "sitl_binary": str(binary),
                     "size": [args.width, args.height], "fps": args.fps}
    sitl = SitlProcess(binary, vicon=vicon, workdir=work / "sitl")
    print(f"sim_flight (sitl): ArduCopter SITL {binary} instance {sitl.instance}, scenario {args.scenario}, vision "
          f"{'SITL vicon (ideal)' if vicon else f'camera {args.width}x{args.height} @ {args.fps:g} fps -> vps_node'}"
          f", real time", flush=True)
    codes: dict = {}
    with sitl:
        pilot = Pilot(sitl.url("pilot"), pad_origin()).connect()
        try:
            if vicon:
                threading.Thread(target=pilot.set_origin, args=pad_origin(), daemon=True).start()
                # the baseline's camera loss: SITL's motion capture fails for the same 3 s
                result = run_scenario(args.scenario, pilot, cover=lambda on: pilot.set_param("SIM_VICON_FAIL", int(on)),
                                      **_scenario_kw(args))
            else:
                result, codes = _fly_chain(args, work, sitl, pilot, board, aim, size, effects)
        finally:
            pilot.close()
        summary["sitl_exit"] = sitl.stop()
        summary["sitl_log_tail"] = sitl.tail(8)
    summary["figures"] = result.figures
    for c in result.checks:
        verdict.judge(c["check"], c["passed"], c["detail"])
    died = {n: c for n, c in codes.items() if c not in (0, -2)}
    if not vicon:
        verdict.judge("processes", not died, "every process ran and stopped with exit code 0" if not died else
                      "failed: " + ", ".join(f"{n} (exit {c})" for n, c in died.items()))
        summary["image"] = json.loads((work / "monitor.json").read_text()) if (work / "monitor.json").exists() else {}
    _print_figures(result)
    png = (args.summary.with_suffix(".png") if args.summary else work / "flight.png")
    try:
        plot_flight(pilot, result, png)
        summary["plot"] = str(png)
        print(f"sim_flight: trajectory plot: {png}")
    except Exception as exc:  # a plot is a report, never a failed flight
        print(f"sim_flight: no plot ({type(exc).__name__}: {exc})", file=sys.stderr)
    if not vicon:
        from rpa_sim.sim_flight import report_vps

        bag = args.bag or work / "bag"
        try:
            report_vps(bag, summary, args.verbose)
        except Exception as exc:  # the bag is a report: a flight without one is still judged on its truth
            print(f"sim_flight: no VPS report from the bag ({type(exc).__name__}: {exc})", file=sys.stderr)
        print(f"sim_flight: bag: {bag}  (analyse again: ./rpa run rpa_vision_bringup analyze_flight {bag})")
    return summary


def _scenario_kw(args: argparse.Namespace) -> dict:
    kw: dict = {}
    if args.hold is not None:
        kw["hold_s"] = args.hold
    return kw


def _fly_chain(args, work, sitl, pilot, board, aim, size, effects):
    from rpa_sim.sim_flight import _wait_until_ready
    from rpa_sim.sitl.scenarios import run_scenario
    from rpa_vision_bringup.runner import Runner

    specs = plan(args, work, sitl, board, aim, size, effects)
    quiet = () if args.verbose else tuple(s.name for s in specs)
    with Runner(quiet=quiet) as run:
        for spec in specs:
            if spec.name == "camera":
                _wait_until_ready(run)
            run.start(spec)
            time.sleep(0.3)
        ros = RosSide()
        try:
            died = run.failed()
            if died:
                from rpa_sim.sitl.scenarios import ScenarioResult
                result = ScenarioResult(args.scenario)
                result.judge("flight", False, f"{died[0][0]} exited with code {died[0][1]} before the flight")
            else:
                result = run_scenario(args.scenario, pilot, cover=ros.cover_camera, health=ros.bridge_health,
                                      **_scenario_kw(args))
        finally:
            ros.close()
            codes = run.stop()
        for name, code in codes.items():
            if code not in (0, -2):
                tail = "\n".join(f"  [{name}] {x}" for x in run.captured.get(name, [])[-15:])
                print(f"sim_flight: {name} stopped with exit code {code}; the end of its log:\n{tail}",
                      file=sys.stderr)
    return result, codes


def _print_figures(result: object) -> None:
    f = result.figures
    if "horizontal_error_p95_m" in f:
        print(f"sim_flight: hover at {f['hold_point_ned_m'][2]:.2f} m NED for {f['hold_s']:.0f} s: true horizontal "
              f"error median {100 * f['horizontal_error_median_m']:.1f} cm, p95 "
              f"{100 * f['horizontal_error_p95_m']:.1f} cm, max {100 * f['horizontal_error_max_m']:.1f} cm")
    ekf = f.get("ekf", {})
    if ekf.get("reports"):
        print("sim_flight: EKF3 test ratios (median / p95): " + ", ".join(
            f"{k.replace('_variance', '')} {v['median']:.2f} / {v['p95']:.2f}" for k, v in ekf.items()
            if isinstance(v, dict)) + f"; all navigation flags on {100 * ekf['nav_flags_share']:.0f} % of reports")
    ev = f.get("ekf_vs_truth", {})
    if ev.get("samples"):
        print(f"sim_flight: EKF3 position vs truth: horizontal median {100 * ev['horizontal_median_m']:.1f} cm, "
              f"p95 {100 * ev['horizontal_p95_m']:.1f} cm; height {100 * ev['height_error_median_m']:+.1f} cm")
    if "cross_track_p95_m" in f:
        print(f"sim_flight: square {f['square_m']:g} m at up to {f['speed_mps']:g} m/s ({f['laps']} laps in "
              f"{f['path_s']:.1f} s, mean {f['mean_speed_mps']:.2f} m/s, top {f['max_speed_mps']:.2f} m/s): "
              f"cross-track median {100 * f['cross_track_median_m']:.1f} cm, p95 "
              f"{100 * f['cross_track_p95_m']:.1f} cm, max {100 * f['cross_track_max_m']:.1f} cm")
    if "drift_max_m" in f:
        print(f"sim_flight: camera covered {f['cover_s']:.1f} s: drift max {100 * f['drift_max_m']:.1f} cm, EKF "
              f"flags off for {f['ekf_flags_lost_for_s']:.1f} s, navigating on vision again "
              f"{f['ekf_recovered_after_uncover_s']:.1f} s after uncovering; ArduPilot said: "
              + "; ".join(f"{t:+.1f} s {x}" for t, x in f["events"][:12]))
    td = f.get("landing")
    if td:
        print(f"sim_flight: touchdown (SITL truth) {100 * td['touchdown_offset_m']:.1f} cm from the pad's centre "
              f"(north {100 * td['touchdown_ne_m'][0]:.1f}, east {100 * td['touchdown_ne_m'][1]:.1f} cm), "
              f"{td['descent_s']:.1f} s after LAND")


def plot_flight(pilot: object, result: object, png: Path) -> None:
    """The true track and the EKF's over the flight (top view and height), for a person to look at."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    s = pilot.history.samples()
    t0 = s[0].t
    p = np.array([x.p_ned for x in s])
    t = np.array([x.t - t0 for x in s])
    loc = np.array([v for _, v in pilot.log.local]) if pilot.log.local else np.zeros((0, 3))
    tl = np.array([tt - t0 for tt, _ in pilot.log.local])
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.8))
    ax[0].plot(p[:, 1] * 100, p[:, 0] * 100, lw=1, label="truth (SIM_STATE)")
    if len(loc):
        ax[0].plot(loc[:, 1] * 100, loc[:, 0] * 100, lw=0.8, alpha=0.7, label="EKF3 (LOCAL_POSITION_NED)")
    ax[0].plot([0], [0], "k+", ms=12, label="pad centre")
    ax[0].set(xlabel="east (cm)", ylabel="north (cm)", title=f"{result.name}: top view")
    ax[0].axis("equal")
    ax[0].legend(fontsize=8)
    ax[1].plot(t, -p[:, 2], lw=1, label="truth height")
    if len(loc):
        ax[1].plot(tl, -loc[:, 2], lw=0.8, alpha=0.7, label="EKF3 height")
    ax[1].plot(t, np.hypot(p[:, 0], p[:, 1]), lw=1, label="truth horizontal distance from pad")
    ax[1].set(xlabel="time (s)", ylabel="m", title="height and offset")
    ax[1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(png, dpi=90)
    plt.close(fig)
