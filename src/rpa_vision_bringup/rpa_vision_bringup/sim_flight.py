"""The main job: a simulated flight, with no camera or autopilot attached.

``./rpa sim`` (or ``./rpa run rpa_vision_bringup sim_flight``) starts, each in its
own process as on the aircraft:

- ``camera_node`` with the synthetic camera (``source:=sim``) at 1280x720, 30 fps;
- ``flight_monitor``, a consumer that measures what actually arrives over the
  ROS topic (rate, latency, missing frames).

It runs for ``--duration`` seconds from the first received frame (the sim camera
needs a few seconds to set up its renderer), stops everything with SIGINT and
prints the received rate and latency. Exit code 0 when the stream arrived at (at least) 95 %
of the requested rate, 1 otherwise, 2 for a usage error.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

from rpa_common.cli import cli_main
from rpa_common.errors import UserError

from rpa_vision_bringup.runner import ProcessSpec, Runner

STARTUP_TIMEOUT_S = 30.0  # until the first frame arrives


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="sim_flight", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--duration", type=float, default=10.0, help="seconds of flight (default 10)")
    p.add_argument("--fps", type=float, default=30.0, help="camera rate (default 30)")
    p.add_argument("--width", type=int, default=1280)
    p.add_argument("--height", type=int, default=720)
    p.add_argument("--trajectory", default="hover", help="sim trajectory name (default hover)")
    p.add_argument("--summary", type=Path, default=None, help="write the summary JSON here")
    p.add_argument("--verbose", action="store_true", help="show every node's log lines")
    return p


def _run(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    if args.duration <= 0 or args.fps <= 0 or args.width <= 0 or args.height <= 0:
        raise UserError("--duration, --fps, --width and --height must be positive")
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    tmp = Path(tempfile.mkdtemp(prefix="rpa_sim_"))
    mon_json = tmp / "monitor.json"
    camera = ProcessSpec("camera", "rpa_vps", "camera_node", params={
        "source": "sim", "fps": args.fps, "width": args.width, "height": args.height,
        "encoding": "bgr8", "sim_trajectory": args.trajectory})
    monitor = ProcessSpec("flight_monitor", "rpa_vision_bringup", "flight_monitor", params={
        "expected_fps": args.fps, "summary_path": str(mon_json), "duration_s": args.duration})
    print(f"sim_flight: camera sim {args.width}x{args.height} @ {args.fps:g} fps -> flight_monitor "
          f"(separate processes), {args.duration:g} s", flush=True)
    quiet = () if args.verbose else ("camera",)
    with Runner(quiet=quiet) as run:
        run.start(monitor)
        time.sleep(1.0)
        run.start(camera)
        died = run.wait_any(args.duration + STARTUP_TIMEOUT_S)
        codes = run.stop()
    died = [(n, c) for n, c in died if not (n == "flight_monitor" and c == 0)]
    if died:
        for name, code in died:
            tail = "\n".join(run.captured.get(name, [])[-5:])
            print(f"sim_flight: {name} exited early with code {code}\n{tail}", file=sys.stderr)
        return 1
    if not mon_json.exists():
        print(f"sim_flight: the monitor wrote no summary (exit codes {codes})", file=sys.stderr)
        return 1
    summary = json.loads(mon_json.read_text())
    summary["requested_fps"] = args.fps
    if args.summary:
        args.summary.write_text(json.dumps(summary, indent=2))
    print(f"\nsim_flight: received {summary['frames']} frames at {summary['rate_hz']:.2f} fps "
          f"(requested {args.fps:g}), missing {summary['missing']}, latency median "
          f"{summary['latency_median_ms']:.1f} ms / p95 {summary['latency_p95_ms']:.1f} ms")
    return 0 if summary["rate_hz"] >= 0.95 * args.fps else 1


def main(argv: Sequence[str] | None = None) -> int:
    return cli_main(_run, argv, prog="sim_flight")


if __name__ == "__main__":
    raise SystemExit(main())
