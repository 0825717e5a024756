"""``analyze_flight BAG``: post-flight analysis of a recorded rosbag2 bag.

Prints per-topic rates, gaps and latencies, and, where the bag holds both the VPS
estimate and a ground-truth reference, the VPS accuracy (RMSE, std, median per axis and
3-D, per range bin, and the thesis-style table); with ``--vps-params`` also the vehicle's
accuracy in map. ``--compare OLD_BAG`` compares this run with another frame by frame
(a replay with new parameters against the recorded flight). Writes ``report.json`` (full
precision) and ``accuracy.png`` into ``--out``; ``--tum DIR`` and ``--csv FILE`` export
the trajectories for evo.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from rpa_common.cli import cli_main
from rpa_common.errors import UserError, read_user_file
from rpa_common.stamps import header_stamp_s
from tqdm import tqdm

from rpa_common import names
from rpa_vision_bringup import analysis as an
from rpa_vision_bringup.recording import bag_state, read_bag


def _parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="analyze_flight", description=__doc__.split("\n\n")[0])
    p.add_argument("bag", type=Path, help="rosbag2 folder (with metadata.yaml)")
    p.add_argument("--out", type=Path, default=None, help="output folder (default: <bag>_analysis)")
    p.add_argument("--namespace", default=None, metavar="NS",
                   help="the pipeline's namespace, e.g. /uav1 (default: the one the bag's VPS topics are "
                        "under; a bag of several vehicles needs it)")
    p.add_argument("--estimate", default=None,
                   help=f"estimate topic (default {names.VPS_TARGET_POSE} in the namespace; relative names "
                        "resolve there)")
    p.add_argument("--reference", default=None,
                   help=f"reference topic (default {names.CAMERA_GROUND_TRUTH} in the namespace)")
    p.add_argument("--vehicle-estimate", default=None,
                   help=f"vehicle pose topic (default {names.VPS_VEHICLE_POSE} in the namespace)")
    p.add_argument("--vps-params", type=Path, default=None,
                   help="vps_node's parameters (a ROS params file, /**/vps_node: ros__parameters: ...): the board, "
                        "its placement and the camera extrinsics, for the vehicle truth in map")
    p.add_argument("--compare", type=Path, default=None, metavar="OLD_BAG",
                   help="compare this run's poses with another bag's, frame by frame by header stamp")
    p.add_argument("--tolerance-ms", type=float, default=1.0, help="stamp association tolerance")
    p.add_argument("--tum", type=Path, default=None, metavar="DIR", help="write the trajectories in TUM format")
    p.add_argument("--csv", type=Path, default=None, metavar="FILE", help="write the matched frames as CSV")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    return p.parse_args(argv)


def load_vps_params(path: Path) -> dict[str, Any]:
    """vps_node's parameters from a ROS params file (``/**/vps_node:``, ``vps_node:`` or ``/**:``
    with ``ros__parameters``) or a flat mapping of them."""
    text = read_user_file(path, "--vps-params file")
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise UserError(f"--vps-params {path}: not YAML ({str(exc).splitlines()[0]})") from None
    if not isinstance(data, dict):
        raise UserError(f"--vps-params {path}: expected a mapping of parameters")
    for key in ("/**/vps_node", "vps_node", "/vps_node", "/**"):
        node = data.get(key)
        if isinstance(node, dict) and isinstance(node.get("ros__parameters"), dict):
            return node["ros__parameters"]
    nested = [v["ros__parameters"] for v in data.values() if isinstance(v, dict) and "ros__parameters" in v]
    return nested[0] if len(nested) == 1 else data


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


_IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")


def _message_count(bag: Path) -> int | None:
    """What metadata.yaml says the bag holds (for the progress bar), or None."""
    try:
        meta = yaml.safe_load(read_user_file(bag / "metadata.yaml", "bag metadata"))
        return int(meta["rosbag2_bagfile_information"]["message_count"])
    except Exception:
        return None


def _bag_topics(bag: Path) -> list[str]:
    """The topics metadata.yaml lists (empty when it cannot be read: an unfinished bag)."""
    try:
        meta = yaml.safe_load(read_user_file(bag / "metadata.yaml", "bag metadata"))
        return [t["topic_metadata"]["name"] for t in meta["rosbag2_bagfile_information"]["topics_with_message_count"]]
    except Exception:
        return []


def _namespace(bag: Path, given: str | None) -> str:
    """The pipeline namespace to analyse in ``bag``: ``--namespace``, else the only one the bag's VPS
    topics are under (the root when there are none, or when the root is among them)."""
    found = an.bag_namespaces(_bag_topics(bag))
    if given is not None:
        try:
            ns = names.normalize_namespace(given)
        except ValueError as exc:
            raise UserError(f"--namespace: {exc}") from None
        if found and ns not in found:
            raise UserError(f"--namespace {ns or '/'}: {bag} has no pipeline there; its namespaces: "
                            + ", ".join(f or "/ (the root)" for f in found))
        return ns
    if not found or "" in found:
        return ""
    if len(found) > 1:
        raise UserError(f"{bag} holds the pipelines of several namespaces ({', '.join(found)}): "
                        "choose one with --namespace")
    print(f"analyze_flight: note: analysing namespace {found[0]} (the only one in {bag.name})", flush=True)
    return found[0]


def _resolve_topics(args: argparse.Namespace) -> None:
    """--estimate, --reference, --vehicle-estimate and the status topic as absolute bag topics in
    the namespace (given or detected)."""
    args.ns = ns = _namespace(args.bag, args.namespace)
    default = an.flight_topics(ns)
    args.estimate = names.resolve(args.estimate, ns) if args.estimate else default.estimate
    args.reference = names.resolve(args.reference, ns) if args.reference else default.reference
    args.vehicle_estimate = names.resolve(args.vehicle_estimate, ns) if args.vehicle_estimate else default.vehicle
    args.status_topic = default.status


def _read(bag: Path, pose_topics: Sequence[str], status_topic: str = an.VPS_STATUS
          ) -> tuple[int, list, dict[str, list], list]:
    """(message count, (topic, stamp, msg) per message with images cut to their header,
    the messages of each of ``pose_topics``, the messages of ``status_topic``)."""
    msgs: list[tuple[str, int, object]] = []
    poses: dict[str, list] = {t: [] for t in pose_topics}
    status = []
    n = 0
    bar = tqdm(read_bag(bag), total=_message_count(bag), unit="msg", desc=f"reading {bag.name}",
               mininterval=0.5, disable=None, file=sys.stderr)
    for m in bar:
        n += 1
        if m.msgtype not in _IMAGE_TYPES:  # keep images out of memory
            msgs.append((m.topic, m.timestamp_ns, m.msg))
        else:
            msgs.append((m.topic, m.timestamp_ns, _HeaderOnly(m.msg.header)))
        if m.topic in poses:
            poses[m.topic].append(m.msg)
        if m.topic == status_topic:
            status.append(m.msg)
    if n == 0:
        raise UserError(f"bag {bag} holds no messages")
    return n, msgs, poses, status


def _unfinished_note(bag: Path) -> None:
    unfinished = bag_state(bag)
    if unfinished:
        print(f"analyze_flight: note: {unfinished}; reading what is complete of {bag} "
              f"(repair it with: recorder --reindex {bag})", flush=True)


def _check_options(args: argparse.Namespace) -> Any:
    """The checked output options and --vps-params: vps_node's frame chain (None without it)."""
    if args.compare is not None:
        _output_folder(args.compare, None)  # the same checks for the other bag
    params = load_vps_params(args.vps_params) if args.vps_params is not None else None
    chain = None
    if params is not None:
        try:
            chain = an.vps_frame_chain(params)
        except Exception as exc:
            raise UserError(f"--vps-params {args.vps_params}: {exc}") from None
    if args.csv is not None and args.csv.is_dir():
        raise UserError(f"--csv {args.csv} is a folder; give a file name")
    if args.tum is not None and args.tum.exists() and not args.tum.is_dir():
        raise UserError(f"--tum {args.tum} exists and is not a folder")
    return chain


def _add_time_base(report: dict, msgs: list, skipped: list[str]) -> None:
    stamps = [header_stamp_s(m) for _, _, m in msgs if hasattr(m, "header")]
    report["time_base"] = tb = an.time_base(report["topics"], stamps)
    if tb["sim_time"]:
        for entry in report["topics"].values():
            if "latency_median_ms" in entry:
                entry["latency_meaningful"] = False
        skipped.append(f"receive latency skipped: not meaningful on a sim-time bag ({tb['why']}); "
                       "vps_track's latency (the node's own) still is")


def _add_target_accuracy(args: argparse.Namespace, report: dict, poses: dict, series: dict, tol: float,
                         out: Path, reports: dict, skipped: list[str]) -> None:
    missing = [f"no messages on {t}" for t in (args.estimate, args.reference) if not poses[t]]
    if missing:
        report["accuracy_skipped"] = "; ".join(missing)
        skipped.append(f"target accuracy skipped: {report['accuracy_skipped']} "
                       "(set the topics with --estimate / --reference)")
        return
    rep = an.accuracy(series[args.estimate], series[args.reference], tol)
    reports["target"] = rep
    report["accuracy"] = rep.summary()
    report["thesis_table"] = an.thesis_table(rep, series[args.estimate].t)
    an.plot_accuracy(rep, str(out / "accuracy.png"))


def _add_vehicle_accuracy(args: argparse.Namespace, chain: Any, report: dict, poses: dict, series: dict,
                          tol: float, reports: dict, skipped: list[str]) -> Any:
    """The vehicle's accuracy in map; returns its truth series (None when skipped)."""
    ref = series[args.reference]
    if chain is None:
        skipped.append("vehicle accuracy skipped: needs the board placement and camera extrinsics (--vps-params FILE)")
    elif not len(ref):
        skipped.append(f"vehicle accuracy skipped: no ground truth on {args.reference}")
    elif not poses[args.vehicle_estimate]:
        skipped.append(f"vehicle accuracy skipped: no messages on {args.vehicle_estimate}")
    else:
        truth = an.vehicle_truth(ref, chain)
        # binned by the camera-to-board range of the frame, as the target is
        vrep = an.accuracy(series[args.vehicle_estimate], truth, tol, ref_range_m=np.linalg.norm(ref.p, axis=1))
        reports["vehicle"] = vrep
        report["vehicle_accuracy"] = vrep.summary()
        return truth
    return None


def _add_compare(args: argparse.Namespace, report: dict, poses: dict, series: dict, tol: float,
                 skipped: list[str]) -> None:
    _unfinished_note(args.compare)
    # The old bag may be of another namespace (a /uav1 flight replayed in the root): the same
    # topics in its own one.
    old_ns = args.ns if args.ns in an.bag_namespaces(_bag_topics(args.compare)) else _namespace(args.compare, None)
    prefix = args.ns + "/"

    def in_old(topic: str) -> str:
        return names.resolve(topic[len(prefix):], old_ns) if topic.startswith(prefix) else topic

    _, _, old, _ = _read(args.compare, (in_old(args.estimate), in_old(args.vehicle_estimate)))
    report["compare"] = {"old_bag": str(args.compare)}
    for name, topic in (("target", args.estimate), ("vehicle", args.vehicle_estimate)):
        if not poses[topic] or not old[in_old(topic)]:
            where = f"{topic} in this bag" if not poses[topic] else f"{in_old(topic)} in {args.compare}"
            skipped.append(f"compare {name} skipped: no messages on {where}")
            continue
        report["compare"][name] = an.compare(series[topic], an.PoseSeries.from_msgs(old[in_old(topic)]), tol)


def _write_tum(folder: Path, args: argparse.Namespace, report: dict, series: dict, truth: Any) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    written = {"target_estimate": series[args.estimate], "target_reference": series[args.reference],
               "vehicle_estimate": series[args.vehicle_estimate]}
    if truth is not None:
        written["vehicle_reference"] = truth
    for name, s in written.items():
        if len(s):
            an.write_tum(str(folder / f"{name}.tum"), s)
    report["tum"] = sorted(f"{k}.tum" for k, s in written.items() if len(s))


def _run(argv: Sequence[str] | None) -> int:
    args = _parse_args(argv)
    out = _output_folder(args.bag, args.out)
    chain = _check_options(args)
    _unfinished_note(args.bag)
    _resolve_topics(args)
    topics = (args.estimate, args.reference, args.vehicle_estimate)
    n, msgs, poses, status = _read(args.bag, topics, args.status_topic)
    out.mkdir(parents=True, exist_ok=True)
    skipped: list[str] = []
    report: dict = {"bag": str(args.bag), "messages": n, "topics": an.topic_stats(msgs)}
    _add_time_base(report, msgs, skipped)
    if status:
        report["vps_track"] = an.track_summary(status)
    series = {t: an.PoseSeries.from_msgs(poses[t]) for t in topics}
    tol = args.tolerance_ms / 1000.0
    reports: dict[str, an.AccuracyReport] = {}
    _add_target_accuracy(args, report, poses, series, tol, out, reports, skipped)
    truth = _add_vehicle_accuracy(args, chain, report, poses, series, tol, reports, skipped)
    if args.compare is not None:
        _add_compare(args, report, poses, series, tol, skipped)
    if args.tum is not None:
        _write_tum(args.tum, args, report, series, truth)
    if args.csv is not None:
        args.csv.parent.mkdir(parents=True, exist_ok=True)
        an.write_csv(str(args.csv), reports)
    report["skipped"] = skipped
    (out / "report.json").write_text(json.dumps(report, indent=2))
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        _print(report)
    if skipped:
        print("analyze_flight: " + "; ".join(skipped), file=sys.stderr if args.json else sys.stdout,
              flush=True)
    print(f"analyze_flight: wrote {out / 'report.json'}" + (" and accuracy.png" if "accuracy" in report else ""))
    return 0


class _HeaderOnly:
    def __init__(self, header: object) -> None:
        self.header = header


def _print(report: dict) -> None:
    sim = report.get("time_base", {}).get("sim_time", False)
    print(f"{'topic':40s} {'msgs':>7s} {'rate Hz':>8s} {'missing':>8s} {'lat med ms':>10s}")
    for topic, s in report["topics"].items():
        rate = s.get("rate_hz_from_stamps", math.nan)
        lat = s.get("latency_median_ms", math.nan)
        lat_s = "sim time" if sim and "latency_median_ms" in s else f"{lat:.2f}"
        print(f"{topic:40s} {s['messages']:7d} {rate:8.2f} {s.get('missing', 0):8d} {lat_s:>10s}")
    if sim:
        print(f"(sim-time bag: {report['time_base']['why']}; receive latency is not meaningful)")
    trk = report.get("vps_track")
    if trk:
        print(f"\nVPS track: {trk['detected']}/{trk['processed_frames']} processed frames with a pose "
              f"({100 * trk['detection_rate']:.1f} %), resets {trk['resets']}, "
              f"latency median {trk['latency_median_ms']:.1f} ms, rejected {trk['rejected'] or 'none'}")
    for key, title in (("accuracy", "VPS accuracy"),
                       ("vehicle_accuracy", "VPS vehicle accuracy (base_link in map)")):
        acc = report.get(key)
        if not acc:
            continue
        print(f"\n{title}: {acc['matched']}/{acc['reference_frames']} frames matched, "
              f"mean error {1000 * acc['position_error_mean_m']:.3f} mm "
              f"({acc['percent_of_range_mean']:.3f} % of range), rotation {acc['rotation_error_mean_deg']:.2f} deg")
        _print_stats(acc["position_error_m"])
        print(f"{'range (m)':>12s} {'frames':>7s} {'det %':>6s} {'mean mm':>8s} {'rmse mm':>8s} {'max mm':>8s} "
              f"{'% range':>8s}")
        for b in acc["bins"]:
            print(f"{b['range_lo_m']:5.2f}-{b['range_hi_m']:<5.2f} {b['frames']:8d} {100 * b['detection_rate']:6.1f} "
                  f"{1000 * b['mean_err_m']:8.3f} {1000 * b['rmse_m']:8.3f} {1000 * b['max_err_m']:8.3f} "
                  f"{b['percent_of_range']:8.3f}")
    th = report.get("thesis_table")
    if th:
        md, ur = th["mean_difference_m"], th["update_rate"]
        print("\nThesis-style table (target; thesis figures from its chapter 6, Table 6.8):")
        print(f"  mean difference x / y / z: {1000 * md['x']:.3f} / {1000 * md['y']:.3f} / {1000 * md['z']:.3f} mm; "
              f"mean 3-D error {1000 * th['mean_error_3d_m']:.3f} mm")
        print(f"  update rate min / mean / max: {ur['min_hz']:.1f} / {ur['mean_hz']:.1f} / {ur['max_hz']:.1f} Hz "
              f"(thesis {ur['thesis_min_hz']:g} / {ur['thesis_mean_hz']:g} / {ur['thesis_max_hz']:g} Hz)")
        print(f"  {'range (m)':>11s} {'dx mm':>8s} {'dy mm':>8s} {'dz mm':>8s} {'% range':>8s} {'thesis %':>9s}")
        for b in th["bins"]:
            d = b["mean_diff_m"]
            ref = "" if b["thesis_percent_of_range"] is None else f"{b['thesis_percent_of_range']:g}"
            print(f"  {b['range_lo_m']:5.2f}-{b['range_hi_m']:<5.2f} {1000 * d[0]:8.3f} {1000 * d[1]:8.3f} "
                  f"{1000 * d[2]:8.3f} {b['percent_of_range']:8.3f} {ref:>9s}")
    cmp_ = report.get("compare")
    if cmp_:
        print(f"\nCompared with {cmp_['old_bag']} (this run - that one, by header stamp):")
        for name in ("target", "vehicle"):
            c = cmp_.get(name)
            if c:
                print(f"  {name}: {c['both']} frames in both, {c['only_new']} only here, {c['only_old']} only there; "
                      f"rotation difference mean {c['rotation_difference_deg']['mean']:.3f} deg")
                _print_stats(c["position_difference_m"], indent="  ")


def _print_stats(st: dict, indent: str = "") -> None:
    """Per-axis and 3-D statistics in mm (printed rounded; report.json has them in full)."""
    print(f"{indent}{'mm':>6s} {'mean':>9s} {'rmse':>9s} {'std':>9s} {'median':>9s} {'max':>9s}")
    for axis in ("x", "y", "z", "3d"):
        s = st[axis]
        cells = " ".join(f"{1000 * s[k]:9.3f}" for k in ("mean", "rmse", "std", "median", "max"))
        print(f"{indent}{axis:>6s} {cells}")


def main(argv: Sequence[str] | None = None) -> int:
    return cli_main(_run, argv, prog="analyze_flight")


if __name__ == "__main__":
    raise SystemExit(main())
