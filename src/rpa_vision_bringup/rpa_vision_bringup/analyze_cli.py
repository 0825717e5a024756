"""``analyze_flight BAG``: post-flight analysis of a recorded rosbag2 bag.

Prints per-topic rates, gaps and latencies, and, where the bag holds both the VPS
estimate and a ground-truth reference, the VPS accuracy per range bin. Writes
``report.json`` and ``accuracy.png`` into ``--out``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path

from rpa_common.cli import cli_main
from rpa_common.errors import UserError

from rpa_vision_bringup import analysis as an
from rpa_vision_bringup.recording import bag_state, read_bag


def _parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="analyze_flight", description=__doc__.split("\n\n")[0])
    p.add_argument("bag", type=Path, help="rosbag2 folder (with metadata.yaml)")
    p.add_argument("--out", type=Path, default=None, help="output folder (default: <bag>_analysis)")
    p.add_argument("--estimate", default=an.VPS_POSE, help=f"estimate topic (default {an.VPS_POSE})")
    p.add_argument("--reference", default=an.GROUND_TRUTH, help=f"reference topic (default {an.GROUND_TRUTH})")
    p.add_argument("--tolerance-ms", type=float, default=1.0, help="stamp association tolerance")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    return p.parse_args(argv)


def _output_folder(bag: Path, out: Path | None) -> Path:
    """The checked output folder for ``bag`` (``--out`` or ``<bag>_analysis``)."""
    if not bag.exists():
        raise UserError(f"bag not found: {bag}")
    if not bag.is_dir():
        raise UserError(f"{bag} is not a bag folder (a rosbag2 bag is a folder with metadata.yaml)")
    out = out or bag.with_name(bag.name + "_analysis")
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {out} exists and is not a folder")
    return out


def _read(bag: Path, pose_topics: Sequence[str]) -> tuple[int, list, dict[str, list], list]:
    """(message count, (topic, stamp, msg) per message with images cut to their header,
    the messages of each of ``pose_topics``, the VPS status messages)."""
    msgs: list[tuple[str, int, object]] = []
    poses: dict[str, list] = {t: [] for t in pose_topics}
    status = []
    n = 0
    for m in read_bag(bag):
        n += 1
        if n % 2000 == 0:
            print(f"analyze_flight: read {n} messages...", flush=True)
        if m.topic != "/camera/image_raw":  # keep images out of memory
            msgs.append((m.topic, m.timestamp_ns, m.msg))
        else:
            msgs.append((m.topic, m.timestamp_ns, _HeaderOnly(m.msg.header)))
        if m.topic in poses:
            poses[m.topic].append(m.msg)
        if m.topic == an.VPS_STATUS:
            status.append(m.msg)
    if n == 0:
        raise UserError(f"bag {bag} holds no messages")
    return n, msgs, poses, status


def _run(argv: Sequence[str] | None) -> int:
    args = _parse_args(argv)
    out = _output_folder(args.bag, args.out)
    unfinished = bag_state(args.bag)
    if unfinished:
        print(f"analyze_flight: note: {unfinished}; reading what is complete "
              f"(repair it with: recorder --reindex {args.bag})", flush=True)
    n, msgs, poses, status = _read(args.bag, (args.estimate, args.reference))
    out.mkdir(parents=True, exist_ok=True)
    report: dict = {"bag": str(args.bag), "messages": n, "topics": an.topic_stats(msgs)}
    if status:
        report["vps_track"] = an.track_summary(status)
    missing = [f"no messages on {t}" for t in (args.estimate, args.reference) if not poses[t]]
    if missing:
        report["accuracy_skipped"] = "; ".join(missing)
    else:
        rep = an.accuracy(an.PoseSeries.from_msgs(poses[args.estimate]),
                          an.PoseSeries.from_msgs(poses[args.reference]), args.tolerance_ms / 1000.0)
        report["accuracy"] = rep.summary()
        an.plot_accuracy(rep, str(out / "accuracy.png"))
    (out / "report.json").write_text(json.dumps(report, indent=2))
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        _print(report)
    if missing:
        print(f"analyze_flight: accuracy skipped: {report['accuracy_skipped']} "
              f"(set the topics with --estimate / --reference)", file=sys.stderr if args.json else sys.stdout,
              flush=True)
    print(f"analyze_flight: wrote {out / 'report.json'}" + (" and accuracy.png" if "accuracy" in report else ""))
    return 0


class _HeaderOnly:
    def __init__(self, header: object) -> None:
        self.header = header


def _print(report: dict) -> None:
    print(f"{'topic':40s} {'msgs':>7s} {'rate Hz':>8s} {'missing':>8s} {'lat med ms':>10s}")
    for topic, s in report["topics"].items():
        rate = s.get("rate_hz_from_stamps", math.nan)
        print(f"{topic:40s} {s['messages']:7d} {rate:8.2f} {s.get('missing', 0):8d} "
              f"{s.get('latency_median_ms', math.nan):10.2f}")
    trk = report.get("vps_track")
    if trk:
        print(f"\nVPS track: {trk['detected']}/{trk['processed_frames']} processed frames with a pose "
              f"({100 * trk['detection_rate']:.1f} %), resets {trk['resets']}, "
              f"latency median {trk['latency_median_ms']:.1f} ms, rejected {trk['rejected'] or 'none'}")
    acc = report.get("accuracy")
    if acc:
        print(f"\nVPS accuracy: {acc['matched']}/{acc['reference_frames']} frames matched, "
              f"mean error {100 * acc['position_error_mean_m']:.2f} cm "
              f"({acc['percent_of_range_mean']:.2f} % of range), rotation {acc['rotation_error_mean_deg']:.2f} deg")
        print(f"{'range (m)':>12s} {'frames':>7s} {'det %':>6s} {'mean cm':>8s} {'max cm':>8s} {'% range':>8s}")
        for b in acc["bins"]:
            print(f"{b['range_lo_m']:5.2f}-{b['range_hi_m']:<5.2f} {b['frames']:8d} {100 * b['detection_rate']:6.1f} "
                  f"{100 * b['mean_err_m']:8.2f} {100 * b['max_err_m']:8.2f} {b['percent_of_range']:8.2f}")


def main(argv: Sequence[str] | None = None) -> int:
    return cli_main(_run, argv, prog="analyze_flight")


if __name__ == "__main__":
    raise SystemExit(main())
