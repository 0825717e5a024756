#!/usr/bin/env python3
"""bench_vps_cpu: vps_node's CPU at 1280 x 720, 30 fps, DDS receive included, against the DDS floor.

Goal (issue 15 item 6): vps_node uses <= 25 % of one core here at 720p and 30 fps.

Frames: a rendered sequence (the thesis board, 7 x 5 x 28 mm, the sim lens, motion blur, JPEG at
stream quality; ``--trajectory`` approach 0.5 -> 2.5 m, or the sim's ``fast`` trajectory) written
to PNG once, then played by ``camera_node`` (image-folder source, looping, at ``--fps``, with the
renderer's true camera_info): the stream costs no rendering, so the node's CPU is not measured on a
machine busy rendering, and every case sees the same images.

Cases, each over ``--seconds`` after a warm-up, alternated ``--repeats`` times (medians), with the same camera_node:

- ``dds floor``: a bare rclpy subscriber process (this script with ``--subscriber``) receiving
  camera/image_raw with the sensor-data QoS vps_node uses and doing nothing with it, with large
  freed buffers kept (``rpa_common.memory``, as ``run_node`` does for every node): the cost of
  receiving a 2.7 MB image 30 times a second in Python, which vps_node cannot go below.
- ``dds floor, serialized``: the same with ``raw=True`` (the CDR bytes, no Python message).
- ``dds floor, glibc malloc``: the same with ``RPA_KEEP_LARGE_BUFFERS=0`` (glibc's defaults).
- ``vps_node``: the node as ``./rpa sim`` starts it (the board parameters above); ``, before`` with
  ``RPA_KEEP_LARGE_BUFFERS=0`` (as before); ``, mono8 stream`` with camera_node publishing ``mono8``
  (a third of the bytes; vps_node takes any encoding). Issue 21 item 6: a cheaper input is kept
  only if it wins here. A ``camera/image_raw/compressed`` subscription (camera_node's JPEG decoded
  to grey) was measured here at 1.06x vps_node's CPU per frame (11.13 vs 10.47 ms, one --quick
  run, load 5-7) and not kept; ``cv2.IMREAD_REDUCED_GRAYSCALE_2`` decoded a 720p JPEG of quality 80
  no faster than the full size (1.61 vs 1.56 ms). (``vps_node, serialized``, the node's former
  ``image_transport_raw: true``, measured no cheaper and was removed with that parameter, issue 25.)

Measured here (3 x 8 s, load average 2.2-2.5, CPU ms per frame / % of a core at 30 fps; an earlier
case list, same processes): floor 2.20 / 6.6 %, serialized 2.24 / 6.7 %, glibc malloc 8.31 / 24.9 %
(60,000 minor page faults/s: the receive cost was page faults); vps_node with rclpy's Image 9.96 /
29.9 %, serialized 10.33 / 31.0 %, glibc malloc 10.75 / 32.2 %. The goal is not met: see
src/rpa_vps/docs/vps.md.

CPU % of one core = (utime + stime) of the process, from /proc/<pid>/stat, over wall time; also per
frame and scaled to the nominal rate, as this shared machine does not always deliver 30 fps.
Also reported: frames received / processed by vps_node (from vps/status), and the floor's
received rate. Writes bench_results/vps_cpu.json. The machine is shared (2 cores): the load
average is printed beside the figures.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[2]
GOAL_PCT = 25.0
_GLIBC = {"RPA_KEEP_LARGE_BUFFERS": "0"}
CAMERA_ENCODING = "camera encoding"
"""A case parameter for camera_node, not vps_node: the stream's encoding (default bgr8)."""
CASES: tuple[tuple[str, str, dict, dict], ...] = (  # name, what, vps_node parameters (or raw=), environment
    ("dds floor", "floor", {}, {}),
    ("dds floor, serialized", "floor", {"raw": True}, {}),
    ("dds floor, glibc malloc", "floor", {}, _GLIBC),
    ("vps_node", "node", {}, {}),  # rclpy's Image
    ("vps_node, before", "node", {}, _GLIBC),  # glibc malloc defaults: the node before rpa_common.memory
    ("vps_node, mono8 stream", "node", {CAMERA_ENCODING: "mono8"}, {}),  # camera_node publishing mono8
)
_TICK = os.sysconf("SC_CLK_TCK")


def cpu_s(pid: int) -> float:
    """utime + stime of ``pid`` (s), from /proc/<pid>/stat (fields 14 and 15, after the command name)."""
    stat = Path(f"/proc/{pid}/stat").read_text()
    fields = stat[stat.rindex(")") + 2:].split()
    return (int(fields[11]) + int(fields[12])) / _TICK


def render_frames(folder: Path, trajectory: str, n: int) -> Path:
    """Write ``n`` frames of the bench_vps rig to ``folder`` and its true camera_info; returns the YAML."""
    sys.path.insert(0, str(Path(__file__).parent))
    import bench_vps as B
    from tqdm import tqdm

    from rpa_sim.render import Background, Effects, SimCamera
    from rpa_sim.render import trajectory as sim_trajectory

    sim = SimCamera(B.TRUE_CAMERA, B.BOARD, effects=Effects(**B.STREAM, exposure_s=1 / 60, seed=1), supersampling=2,
                    background=Background("noise", seed=3))
    if trajectory == "fast":
        run = B.Run("fast", n / B.FPS, sim_trajectory.fast(B.BOARD, 1.5).pose)
    else:
        run = B.Run("approach", n / B.FPS, lambda t: B.in_front(0.0, 0.0, 0.5 + 2.0 * t / (n / B.FPS)))
    sim.trajectory = run.trajectory()
    folder.mkdir(parents=True, exist_ok=True)
    for k in tqdm(range(n), desc=f"rendering {trajectory}", unit="frame"):
        cv2.imwrite(str(folder / f"f{k:04d}.png"), sim.frame(k / B.FPS).image)
    return B.TRUE_CAMERA.save(folder.parent / "camera_info.yaml")


def subscriber_main(seconds: float, raw: bool = False) -> int:
    """The DDS floor: receive camera/image_raw and do nothing; print the count when done. ``raw``: take the
    serialized CDR bytes (``create_subscription(raw=True)``), no Python message built."""
    import rclpy
    from rpa_common.memory import keep_large_buffers_unless_disabled
    from rpa_common.qos import SENSOR_QOS
    from sensor_msgs.msg import Image

    from rpa_common import names

    keep_large_buffers_unless_disabled()  # as run_node does for every node
    rclpy.init()
    node = rclpy.create_node("bench_vps_cpu_floor")
    count = [0]

    def on_image(_m: Image) -> None:
        count[0] += 1
    node.create_subscription(Image, names.CAMERA_IMAGE, on_image, SENSOR_QOS, raw=raw)
    end = time.monotonic() + seconds
    try:
        while time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.1)
    except KeyboardInterrupt:
        pass
    print(json.dumps({"received": count[0]}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def measure(proc, seconds: float, warmup_s: float, count=None) -> dict:
    """CPU % of one core of ``proc`` over ``seconds``; with ``count`` (frames so far), also the frames in
    that window and the CPU per frame, and the CPU % that cost would be at the nominal rate."""
    time.sleep(warmup_s)
    c0, t0, n0 = cpu_s(proc.pid), time.monotonic(), count() if count else 0
    time.sleep(seconds)
    c1, t1, n1 = cpu_s(proc.pid), time.monotonic(), count() if count else 0
    m = {"cpu_pct": 100.0 * (c1 - c0) / (t1 - t0), "wall_s": t1 - t0, "load_1min": os.getloadavg()[0]}
    if count:
        m.update(frames=n1 - n0, rate_hz=(n1 - n0) / (t1 - t0), cpu_ms_per_frame=1e3 * (c1 - c0) / max(n1 - n0, 1))
    return m


def measure_floor(args: argparse.Namespace, raw: bool = False, env: dict[str, str] | None = None) -> dict:
    total = args.seconds + args.warmup_s + 2
    sub = subprocess.Popen([sys.executable, __file__, "--subscriber", str(total), *(["--raw"] if raw else [])],
                           stdout=subprocess.PIPE, text=True, env={**os.environ, **(env or {})})
    m = measure(sub, args.seconds, args.warmup_s)
    so, _ = sub.communicate(timeout=30)
    m["received"] = json.loads(so.strip().splitlines()[-1])["received"]
    m["rate_hz"] = m["received"] / total  # its mean over its life (it counts for itself)
    m["cpu_ms_per_frame"] = 10.0 * m["cpu_pct"] / m["rate_hz"]
    return m


def _median_case(runs: list[dict]) -> dict:
    return {k: float(np.median([r[k] for r in runs])) for k in runs[0]}


def report(out: dict, args: argparse.Namespace) -> None:
    """Print the table (medians; per frame and at the nominal rate) and add the derived figures to ``out``."""
    cases = out["cases"]
    for c in cases.values():  # the machine may not keep up 30 fps: per frame, scaled to the nominal rate
        c["cpu_pct_at_nominal_fps"] = c["cpu_ms_per_frame"] * args.fps / 10.0
    floor, vps, before = cases["dds floor"], cases["vps_node"], cases["vps_node, before"]
    out["vps_over_floor_pct"] = vps["cpu_pct_at_nominal_fps"] - floor["cpu_pct_at_nominal_fps"]
    print(f"\nCPU at 1280x720 {args.fps:g} fps ({args.trajectory}, median of {args.repeats} x {args.seconds:g} s per "
          f"case; % of one core, goal vps_node <= {GOAL_PCT:.0f} %)")
    print(f"  case                    | CPU %  | rate Hz | CPU ms / frame | CPU % at {args.fps:g} fps | load 1 min")
    for name, c in cases.items():
        print(f"  {name:23.23s} | {c['cpu_pct']:5.1f}  | {c['rate_hz']:6.1f}  | {c['cpu_ms_per_frame']:10.2f}     | "
              f"{c['cpu_pct_at_nominal_fps']:10.1f}         | {c['load_1min']:.1f}")
    print("  (glibc malloc / before: RPA_KEEP_LARGE_BUFFERS=0, rpa_common.memory off; serialized: raw=True)")
    print(f"  vps_node detected the board on {vps['detected_pct']:.0f} % of its statuses")
    for name in ("vps_node, mono8 stream",):  # issue 21 item 6: a cheaper input, kept only if cheaper
        if name in cases:
            c = cases[name]
            out[f"ratio_{name}"] = c["cpu_ms_per_frame"] / vps["cpu_ms_per_frame"]
            print(f"  {name} / vps_node, CPU per frame: {out[f'ratio_{name}']:.2f} (detected "
                  f"{c['detected_pct']:.0f} %)")
    print(f"  vps_node / before, CPU per frame: {vps['cpu_ms_per_frame'] / before['cpu_ms_per_frame']:.2f}; "
          f"vps_node - floor at {args.fps:g} fps: {out['vps_over_floor_pct']:.1f} % of a core "
          "(shared 2-core machine: noisy)")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="bench_vps_cpu", description=__doc__.split("\n\n")[0])
    p.add_argument("--seconds", type=float, default=20.0, help="measured seconds per case (default 20)")
    p.add_argument("--warmup-s", type=float, default=4.0)
    p.add_argument("--fps", type=float, default=30.0)
    p.add_argument("--frames", type=int, default=150, help="rendered frames, looped (default 150)")
    p.add_argument("--repeats", type=int, default=3, help="alternated floor / vps_node measurements (medians)")
    p.add_argument("--trajectory", choices=("approach", "fast"), default="approach")
    p.add_argument("--out", type=Path, default=ROOT / "bench_results")
    p.add_argument("--quick", action="store_true", help="one 8 s measurement per case")
    p.add_argument("--subscriber", type=float, metavar="SECONDS", help=argparse.SUPPRESS)
    p.add_argument("--raw", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.subscriber is not None:
        return subscriber_main(args.subscriber, args.raw)
    if args.quick:
        args.seconds, args.repeats, args.warmup_s = 8.0, 1, 3.0

    from rpa_common.qos import RELIABLE_QOS
    from rpa_common.testing import node_process, ros_context, wait_for

    from rpa_common import names
    from rpa_interfaces.msg import VpsStatus

    args.out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="bench_vps_cpu_") as tmp:
        yaml = render_frames(Path(tmp) / "frames", args.trajectory, args.frames)
        cam = {"source": str(Path(tmp) / "frames"), "fps": args.fps, "loop": True, "encoding": "bgr8",
               "camera_info_url": str(yaml)}
        out: dict = {"bench": "vps_cpu", "fps": args.fps, "size": [1280, 720], "trajectory": args.trajectory,
                     "seconds": args.seconds, "goal_pct": GOAL_PCT, "cpus": os.cpu_count(), "cases": {}}
        statuses: list = []
        runs: dict[str, list[dict]] = {name: [] for name, *_ in CASES}
        encodings = dict.fromkeys(params.get(CAMERA_ENCODING, "bgr8") for _, _, params, _ in CASES)
        with ros_context("bench_vps_cpu") as node:
            node.create_subscription(VpsStatus, names.VPS_STATUS, statuses.append, RELIABLE_QOS)
            board = {"board_inner_cols": 7, "board_inner_rows": 5, "board_square_size_m": 0.028}
            for enc in encodings:  # one camera_node per stream encoding, its cases alternated under it
                cases = [c for c in CASES if c[2].get(CAMERA_ENCODING, "bgr8") == enc]
                with node_process("rpa_camera", "camera_node", params={**cam, "encoding": enc}) as camera:
                    for rep in range(args.repeats):  # alternated, so a change in the machine's load hits every case
                        for name, kind, params, env in cases:
                            print(f"[{rep + 1}/{args.repeats}] {name} for {args.seconds:g} s ...", flush=True)
                            if kind == "floor":
                                runs[name].append(measure_floor(args, raw=bool(params.get("raw")), env=env))
                                continue
                            node_params = {k: v for k, v in params.items() if k != CAMERA_ENCODING}
                            with node_process("rpa_vps", "vps_node", params={**board, **node_params}, env=env) as vps:
                                if not wait_for(lambda: len(statuses) > 5, 60.0):
                                    raise SystemExit("bench_vps_cpu: no vps/status from vps_node:\n" +
                                                     "\n".join(vps.output_lines))
                                n0 = len(statuses)
                                m = measure(vps, args.seconds, args.warmup_s, count=lambda: len(statuses))
                                window = statuses[n0:]
                                m["detected_pct"] = 100.0 * np.mean([s.detected for s in window]) if window \
                                    else math.nan
                                runs[name].append(m)
                            statuses.clear()
                    if camera.poll() is not None:
                        raise SystemExit("bench_vps_cpu: camera_node died:\n" + "\n".join(camera.output_lines))
            out["cases"] = {name: _median_case(r) for name, r in runs.items()}
            out["runs"] = runs
    report(out, args)
    (args.out / "vps_cpu.json").write_text(json.dumps(out, indent=1))
    print(f"wrote {args.out / 'vps_cpu.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
