"""Post-flight analysis of a recorded bag (pure Python + numpy; plots with matplotlib).

What it answers, in the spirit of evo (core metrics apart from I/O and plotting):

- per topic: messages, rate from the header stamps, gaps, and the receive latency
  (bag time - header stamp);
- VPS accuracy: ``vps/target/pose`` against the simulator's (or a motion-capture
  system's) ``camera/ground_truth/target_pose``, associated by header stamp — both
  carry the stamp of the image they describe, so association is exact; a tolerance
  handles a reference with its own clock. Position error, rotation error, percent of
  range, binned by range (the thesis's Table 6.8 analogue);
- vehicle accuracy: ``vps/vehicle/pose`` (base_link in map) against the vehicle truth
  derived from the ground-truth target pose and vps_node's frame chain (board placement and
  camera extrinsics, :func:`vehicle_truth`);
- statistics per axis (x, y, z of estimate - reference) and in 3-D: mean, RMSE, std
  (population, as evo), median, max (:func:`error_stats`), at full precision;
- the thesis-style table (:func:`thesis_table`): mean difference per axis, update rate and
  percent of range per 50 cm bin, beside the thesis's figures (Table 6.8; 1 / 12 / 42 Hz);
- TUM and CSV export (:func:`write_tum`, :func:`write_csv`) for evo;
- a run compared with another (a replay with new parameters against the recorded flight,
  :func:`compare`), frame by frame by header stamp;
- sim time (:func:`time_base`): a bag on simulated time has no meaningful receive latency;
- VPS track: detections, resets (``vps/status``).
"""

from __future__ import annotations

import csv
import itertools
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from rpa_common.geometry import Pose
from rpa_common.rotations import quaternion_angle
from rpa_common.stamps import header_stamp_s

from rpa_common import names
from rpa_vision_bringup.stats import StreamStats

# The topics of a pipeline in the root namespace (bag topics are absolute); see flight_topics().
VPS_POSE = names.resolve(names.VPS_TARGET_POSE)
GROUND_TRUTH = names.resolve(names.CAMERA_GROUND_TRUTH)
VPS_STATUS = names.resolve(names.VPS_STATUS)
VPS_VEHICLE = names.resolve(names.VPS_VEHICLE_POSE)
CLOCK = names.CLOCK

THESIS_PERCENT_OF_RANGE = {0.5: 2.0, 1.0: 3.0, 1.5: 9.0, 2.0: 17.0}
"""The thesis's Table 6.8: mean position error in percent of range per 50 cm bin (lower edge, m)."""
THESIS_UPDATE_RATE_HZ = (1.0, 12.0, 42.0)
"""The thesis's VPS update rate, min / mean / max (Hz)."""
SIM_TIME_EPOCH_S = 1e9
"""Header stamps below this (before 2001-09-09) are taken as a simulation clock started near 0."""
MAX_CLOCK_RATE_DIFF = 0.05
"""Stamps advancing more than 5 % faster or slower than the recorder's clock are not real time."""
MIN_RATIO_SPAN_S = 2.0
"""Compare the two clocks' rates only over at least this much recording."""


@dataclass(frozen=True)
class FlightTopics:
    """The absolute bag topics of one pipeline: the VPS estimate, the ground truth, the vehicle
    pose and the VPS status."""

    estimate: str
    reference: str
    vehicle: str
    status: str


def flight_topics(namespace: str = "") -> FlightTopics:
    """The topics a pipeline started in ``namespace`` (``""``, ``/uav1``) records."""
    return FlightTopics(*(names.resolve(n, namespace) for n in (
        names.VPS_TARGET_POSE, names.CAMERA_GROUND_TRUTH, names.VPS_VEHICLE_POSE, names.VPS_STATUS)))


def bag_namespaces(topics: Iterable[str]) -> list[str]:
    """The namespaces (``""`` for the root) under which ``topics`` hold a pipeline's VPS poses or
    ground truth, sorted: what a bag of one vehicle (or of a fleet) was recorded under."""
    found = set()
    for t in topics:
        for rel in (names.VPS_TARGET_POSE, names.VPS_VEHICLE_POSE, names.CAMERA_GROUND_TRUTH):
            if t.endswith("/" + rel):
                found.add(t[:-len(rel) - 1])
    return sorted(found)


def associate(t_a: np.ndarray, t_b: np.ndarray, tol_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Indices (ia, ib) pairing each ``t_a`` with its nearest ``t_b`` within ``tol_s``.

    Both inputs are sorted ascending. Each ``t_b`` is used at most once (the closest wins).
    """
    t_a, t_b = np.asarray(t_a, float), np.asarray(t_b, float)
    if t_a.size == 0 or t_b.size == 0:
        return np.zeros(0, int), np.zeros(0, int)
    j = np.clip(np.searchsorted(t_b, t_a), 1, t_b.size - 1) if t_b.size > 1 else np.zeros(t_a.size, int)
    if t_b.size > 1:
        left_closer = np.abs(t_a - t_b[j - 1]) <= np.abs(t_a - t_b[j])
        j = np.where(left_closer, j - 1, j)
    d = np.abs(t_a - t_b[j])
    ok = d <= tol_s
    ia, ib, d = np.nonzero(ok)[0], j[ok], d[ok]
    order = np.lexsort((d, ib))  # per ib, the closest first
    _, first = np.unique(ib[order], return_index=True)
    keep = np.sort(order[first])
    return ia[keep], ib[keep]


@dataclass
class PoseSeries:
    t: np.ndarray
    p: np.ndarray  # (N, 3)
    q: np.ndarray  # (N, 4) x y z w

    @classmethod
    def from_msgs(cls, msgs: Sequence[Any]) -> PoseSeries:
        msgs = sorted(msgs, key=header_stamp_s)
        t = np.array([header_stamp_s(m) for m in msgs])
        p = np.array([[m.pose.position.x, m.pose.position.y, m.pose.position.z] for m in msgs]).reshape(-1, 3)
        q = np.array([[m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z, m.pose.orientation.w]
                      for m in msgs]).reshape(-1, 4)
        return cls(t, p, q)

    def __len__(self) -> int:
        return int(self.t.size)


def error_stats(diff: np.ndarray) -> dict[str, dict[str, float]]:
    """Statistics of signed differences ``diff`` (N, 3) = estimate - reference.

    Per axis (``x``, ``y``, ``z``): mean (the bias), RMSE, std (population, ddof 0, as evo),
    median and max of the absolute value. ``3d``: the same of the Euclidean norm (evo's APE
    translation statistics: rmse, mean, median, std, min, max). Full precision; NaN when empty.
    """
    diff = np.asarray(diff, float).reshape(-1, 3)
    out: dict[str, dict[str, float]] = {}
    for k, name in enumerate("xyz"):
        out[name] = _stats(diff[:, k], signed=True)
    out["3d"] = _stats(np.linalg.norm(diff, axis=1), signed=False)
    return out


def _stats(x: np.ndarray, signed: bool) -> dict[str, float]:
    if not x.size:
        return {k: math.nan for k in ("mean", "rmse", "std", "median", "min", "max")}
    a = np.abs(x)
    return {
        "mean": float(np.mean(x)), "rmse": float(np.sqrt(np.mean(x * x))), "std": float(np.std(x)),
        "median": float(np.median(x)), "min": float(np.min(a if signed else x)), "max": float(np.max(a)),
    }


def _scalar_stats(x: np.ndarray) -> dict[str, float]:
    return _stats(np.asarray(x, float), signed=False)


@dataclass
class AccuracyReport:
    matched: int
    reference_frames: int
    estimates: int
    t: np.ndarray
    range_m: np.ndarray
    pos_err_m: np.ndarray
    rot_err_deg: np.ndarray
    est: np.ndarray
    ref: np.ndarray
    bins: list[dict[str, float]] = field(default_factory=list)
    est_q: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    ref_q: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))

    @property
    def diff(self) -> np.ndarray:
        """Estimate - reference per matched frame (N, 3), m."""
        return self.est - self.ref

    def summary(self) -> dict[str, Any]:
        def stat(x: np.ndarray, f: Any) -> float:
            return float(f(x)) if x.size else math.nan

        pct = 100 * self.pos_err_m / np.maximum(self.range_m, 1e-9)
        return {
            "reference_frames": self.reference_frames,
            "estimates": self.estimates,
            "matched": self.matched,
            "detection_rate": self.matched / self.reference_frames if self.reference_frames else math.nan,
            "position_error_mean_m": stat(self.pos_err_m, np.mean),
            "position_error_median_m": stat(self.pos_err_m, np.median),
            "position_error_max_m": stat(self.pos_err_m, np.max),
            "rotation_error_mean_deg": stat(self.rot_err_deg, np.mean),
            "percent_of_range_mean": stat(pct, np.mean),
            "position_error_m": error_stats(self.diff),
            "rotation_error_deg": _scalar_stats(self.rot_err_deg),
            "bins": self.bins,
        }


def accuracy(est: PoseSeries, ref: PoseSeries, tol_s: float = 1e-3, bin_m: float = 0.5,
             ref_range_m: np.ndarray | None = None) -> AccuracyReport:
    """Errors of ``est`` against ``ref`` (same frame), associated by stamp, binned by range.

    The range of a reference frame is ``ref_range_m`` (one per reference pose; the camera-to-board
    distance for a vehicle pose in map) or, by default, the norm of its position (a target pose in
    the camera frame).
    """
    ia, ib = associate(est.t, ref.t, tol_s)
    pe, pr = est.p[ia], ref.p[ib]
    ref_rng = np.linalg.norm(ref.p, axis=1) if ref_range_m is None else np.asarray(ref_range_m, float)
    rng = ref_rng[ib]
    err = np.linalg.norm(pe - pr, axis=1)
    rot = np.degrees(quaternion_angle(est.q[ia], ref.q[ib])) if ia.size else np.zeros(0)
    bins = []
    if ref.t.size:
        edges = np.arange(math.floor(ref_rng.min() / bin_m) * bin_m, ref_rng.max() + bin_m, bin_m)
        for lo, hi in itertools.pairwise(edges):
            n_ref = int(np.sum((ref_rng >= lo) & (ref_rng < hi)))
            sel = (rng >= lo) & (rng < hi)
            if n_ref == 0:
                continue
            e = err[sel]
            d = pe[sel] - pr[sel]
            bins.append({
                "range_lo_m": round(float(lo), 9), "range_hi_m": round(float(hi), 9),
                "frames": n_ref, "detected": int(sel.sum()),
                "detection_rate": float(sel.sum()) / n_ref,
                "mean_err_m": float(e.mean()) if e.size else math.nan,
                "max_err_m": float(e.max()) if e.size else math.nan,
                "rmse_m": float(np.sqrt(np.mean(e * e))) if e.size else math.nan,
                "mean_diff_m": [float(v) for v in d.mean(axis=0)] if e.size else [math.nan] * 3,
                "percent_of_range": float(np.mean(100 * e / rng[sel])) if e.size else math.nan,
            })
    return AccuracyReport(int(ia.size), int(ref.t.size), int(est.t.size), est.t[ia], rng, err, rot, pe, pr, bins,
                          est.q[ia], ref.q[ib])


def update_rate(t: np.ndarray) -> dict[str, float]:
    """Update rate of a stamped stream: min / max from the longest / shortest gap, mean over the span (Hz)."""
    t = np.sort(np.asarray(t, float))
    dt = np.diff(t)
    dt = dt[dt > 0]
    if not dt.size:
        return {"min_hz": math.nan, "mean_hz": math.nan, "max_hz": math.nan}
    return {"min_hz": float(1 / dt.max()), "mean_hz": float((t.size - 1) / (t[-1] - t[0])),
            "max_hz": float(1 / dt.min())}


def thesis_table(rep: AccuracyReport, estimate_stamps: np.ndarray) -> dict[str, Any]:
    """The thesis's way of reporting (chapter 6): mean difference per axis, the update rate, and the
    percent-of-range error per 50 cm bin, each beside the thesis's own figure where it gave one."""
    d = rep.diff
    return {
        "mean_difference_m": {a: float(d[:, k].mean()) if d.size else math.nan for k, a in enumerate("xyz")},
        "mean_error_3d_m": float(rep.pos_err_m.mean()) if rep.matched else math.nan,
        "update_rate": {**update_rate(estimate_stamps),
                        "thesis_min_hz": THESIS_UPDATE_RATE_HZ[0], "thesis_mean_hz": THESIS_UPDATE_RATE_HZ[1],
                        "thesis_max_hz": THESIS_UPDATE_RATE_HZ[2]},
        "bins": [{"range_lo_m": b["range_lo_m"], "range_hi_m": b["range_hi_m"], "detected": b["detected"],
                  "mean_diff_m": b["mean_diff_m"], "percent_of_range": b["percent_of_range"],
                  "thesis_percent_of_range": THESIS_PERCENT_OF_RANGE.get(round(b["range_lo_m"], 3))}
                 for b in rep.bins],
    }


# ---- vehicle truth -------------------------------------------------------------------------
def vps_frame_chain(params: Mapping[str, Any]) -> Any:
    """vps_node's frame chain (:class:`rpa_vps.vps.FrameChain`) from its parameters (board size,
    ``camera_xyz_m`` / ``camera_rpy_deg``, ``board_xyz_m`` / ``board_rpy_deg``; vps_node's defaults
    for the extrinsics and the placement where absent). The board size must be given."""
    from rpa_camera.target import ChessboardTarget
    from rpa_vps.vps.frames import CAMERA_DOWN_RPY_DEG, FrameChain, pose_from_xyz_rpy_deg

    missing = [k for k in ("board_inner_cols", "board_inner_rows", "board_square_size_m") if k not in params]
    if missing:
        raise ValueError(f"the vps_node parameters lack {', '.join(missing)}")
    target = ChessboardTarget(int(params["board_inner_cols"]), int(params["board_inner_rows"]),
                              float(params["board_square_size_m"]))
    cam = pose_from_xyz_rpy_deg(params.get("camera_xyz_m", (0.0, 0.0, 0.0)),
                                params.get("camera_rpy_deg", CAMERA_DOWN_RPY_DEG))
    board = pose_from_xyz_rpy_deg(params.get("board_xyz_m", (0.0, 0.0, 0.0)),
                                  params.get("board_rpy_deg", (0.0, 0.0, 0.0)))
    return FrameChain(target, cam, board)


def vehicle_truth(target_truth: PoseSeries, chain: Any) -> PoseSeries:
    """base_link in map for every ground-truth target-in-camera pose, through ``chain`` (what
    vps_node does with its estimate, so the vehicle error is the estimate's error carried through
    the same frames)."""
    p = np.zeros((len(target_truth), 3))
    q = np.zeros((len(target_truth), 4))
    for i in range(len(target_truth)):
        v = chain.vehicle(Pose.from_quaternion(target_truth.q[i], target_truth.p[i]))
        p[i], q[i] = v.t, v.to_quaternion()
    return PoseSeries(target_truth.t.copy(), p, q)


# ---- a run against another --------------------------------------------------------------------
def compare(new: PoseSeries, old: PoseSeries, tol_s: float = 1e-4) -> dict[str, Any]:
    """``new`` - ``old`` frame by frame (header stamps within ``tol_s``): how many frames have a pose
    in both, in one only, and the statistics of the differences (position per axis and 3-D, rotation)."""
    ia, ib = associate(new.t, old.t, tol_s)
    d = new.p[ia] - old.p[ib]
    rot = np.degrees(quaternion_angle(new.q[ia], old.q[ib])) if ia.size else np.zeros(0)
    return {"new_poses": len(new), "old_poses": len(old), "both": int(ia.size),
            "only_new": len(new) - int(ia.size), "only_old": len(old) - int(ib.size),
            "position_difference_m": error_stats(d), "rotation_difference_deg": _scalar_stats(rot)}


# ---- time base -----------------------------------------------------------------------------------
def time_base(topics: Mapping[str, Mapping[str, Any]], stamps_s: Sequence[float]) -> dict[str, Any]:
    """``{"sim_time": bool, "why": str}`` from :func:`topic_stats`' result and the header stamps.

    A bag is on simulated time when it holds ``/clock``, when its header stamps start near 0, or when
    they advance at another rate than the recorder's clock (a simulation at 0.8x real time stamped
    from the wall-clock time it started at, recorded on the wall clock: ``sim_flight``'s bags).
    Receive latency (bag time - stamp) then says nothing about the system.
    """
    if CLOCK in topics:
        return {"sim_time": True, "why": "the bag holds /clock"}
    st = np.asarray(stamps_s, float)
    st = st[st > 0]
    if st.size and float(np.median(st)) < SIM_TIME_EPOCH_S:
        return {"sim_time": True, "why": f"header stamps are near 0 (median {float(np.median(st)):.3f} s)"}
    ratios = [e["stamp_clock_ratio"] for e in topics.values()
              if e.get("bag_time_span_s", 0.0) >= MIN_RATIO_SPAN_S and math.isfinite(e.get("stamp_clock_ratio", 0))]
    if ratios:
        r = float(np.median(ratios))
        if abs(r - 1.0) > MAX_CLOCK_RATE_DIFF:
            return {"sim_time": True, "why": f"header stamps advance at {r:.3f}x the recorder's clock "
                                             "(a simulation clock, not real time)"}
    return {"sim_time": False, "why": "wall-clock stamps"}


# ---- export ----------------------------------------------------------------------------------------
def write_tum(path: str, series: PoseSeries) -> None:
    """TUM trajectory format (``timestamp tx ty tz qx qy qz qw``, one pose a line), as evo reads it;
    stamps to the ns, values at full precision (``repr``)."""
    with open(path, "w") as f:
        f.write("# timestamp tx ty tz qx qy qz qw\n")
        for t, p, q in zip(series.t, series.p, series.q, strict=True):
            f.write(f"{t:.9f} " + " ".join(repr(float(v)) for v in (*p, *q)) + "\n")


CSV_COLUMNS = ("series", "stamp_s", "est_x", "est_y", "est_z", "ref_x", "ref_y", "ref_z", "dx", "dy", "dz",
               "error_3d_m", "rotation_error_deg", "range_m")


def write_csv(path: str, reports: Mapping[str, AccuracyReport]) -> None:
    """One row per matched frame of each report (``series`` = its key), full precision."""
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(CSV_COLUMNS)
        for name, rep in reports.items():
            d = rep.diff
            for i in range(rep.matched):
                w.writerow([name, f"{rep.t[i]:.9f}", *map(repr, map(float, rep.est[i])),
                            *map(repr, map(float, rep.ref[i])), *map(repr, map(float, d[i])),
                            repr(float(rep.pos_err_m[i])), repr(float(rep.rot_err_deg[i])),
                            repr(float(rep.range_m[i]))])


def track_summary(status: Sequence[Any]) -> dict[str, Any]:
    """What ``vps/status`` (one message per image the VPS processed) says about the track.

    The VPS drops a frame that is already stale when it reaches it, so frames processed can be
    fewer than frames captured; the detection rate here is over the frames it processed, which
    judges the detector apart from the machine's load.
    """
    status = sorted(status, key=header_stamp_s)
    n = len(status)
    detected = sum(bool(s.detected) for s in status)
    resets = [int(s.reset_counter) for s in status]
    lat = np.array([float(s.latency_ms) for s in status])
    rejected: dict[str, int] = {}
    paths: dict[str, int] = {}
    by_path: dict[str, list[float]] = {}
    for s in status:
        if s.rejected_reason:
            rejected[s.rejected_reason] = rejected.get(s.rejected_reason, 0) + 1
        if s.detected and s.detector_path:
            paths[s.detector_path] = paths.get(s.detector_path, 0) + 1
        key = (s.detector_path or "unnamed path") if s.detected else "no pose"
        by_path.setdefault(key, []).append(float(s.latency_ms))
    return {
        "processed_frames": n,
        "detected": detected,
        "detection_rate": detected / n if n else math.nan,
        "resets": int(sum((b - a) % 256 for a, b in itertools.pairwise(resets))),
        "latency_median_ms": float(np.median(lat)) if n else math.nan,
        "latency_p95_ms": float(np.percentile(lat, 95)) if n else math.nan,
        "rejected": rejected,
        "detector_paths": paths,
        # vps/status latency_ms (image receipt to publication, in vps_node) per detector path, and of the
        # frames without a pose ("no pose": a failed search costs too)
        "latency_by_path": {k: {"frames": len(v), "latency_median_ms": float(np.median(v)),
                                "latency_p95_ms": float(np.percentile(v, 95))} for k, v in sorted(by_path.items())},
    }


def _publisher_key(msg: Any) -> str | None:
    """Which publisher a message on a many-publisher topic came from: a DiagnosticArray's first status
    name (``camera: camera``; each node publishes its own array on /diagnostics); None otherwise."""
    status = getattr(msg, "status", None)
    if isinstance(status, (list, tuple)) and status and hasattr(status[0], "hardware_id"):
        return str(status[0].name)
    return None


def _missing(stamps: list[float]) -> int:
    """Frames missing from one publisher's stream: gaps beyond its median period (StreamStats)."""
    stamps = sorted(stamps)
    dt = np.diff(np.array(stamps))
    dt = dt[dt > 0]
    s = StreamStats(expected_period_s=float(np.median(dt)) if dt.size else None)
    for st in stamps:
        s.add(st, st)
    return s.missing


def topic_stats(messages: Iterable[tuple[str, int, Any]]) -> dict[str, dict[str, Any]]:
    """Per-topic statistics from (topic, bag time ns, decoded msg) tuples.

    ``missing`` counts gaps per publisher: on /diagnostics, where every node publishes its own
    array, per node (``publishers`` says how many), since the interleaved stamps of several
    publishers have no one period to miss frames of."""
    per: dict[str, list[tuple[float, float]]] = {}
    by_pub: dict[str, dict[str, list[float]]] = {}
    counts: dict[str, int] = {}
    for topic, t_ns, msg in messages:
        counts[topic] = counts.get(topic, 0) + 1
        if hasattr(msg, "header"):
            per.setdefault(topic, []).append((header_stamp_s(msg), t_ns * 1e-9))
            key = _publisher_key(msg)
            if key is not None and header_stamp_s(msg) > 0.0:
                by_pub.setdefault(topic, {}).setdefault(key, []).append(header_stamp_s(msg))
    out: dict[str, dict[str, Any]] = {}
    for topic, n in sorted(counts.items()):
        pairs = sorted(per.get(topic, []))
        entry: dict[str, Any] = {"messages": n}
        unstamped = sum(1 for p in pairs if p[0] <= 0.0)
        if unstamped:  # a header stamp of 0: the publisher did not set it
            entry["unstamped"] = unstamped
            pairs = [p for p in pairs if p[0] > 0.0]
        if pairs and float(np.median([p[0] for p in pairs])) < SIM_TIME_EPOCH_S <= float(
                np.median([p[1] for p in pairs])):
            entry["stamps"] = "unset (header stamps near 0 in a wall-clock bag): no rate, gaps or latency"
        elif len(pairs) > 1:
            stamps = np.array([p[0] for p in pairs])
            rx = np.array([p[1] for p in pairs])
            dt = np.diff(stamps)
            dt = dt[dt > 0]
            period = float(np.median(dt)) if dt.size else None
            s = StreamStats(expected_period_s=period)
            for st, t_rx in pairs:
                s.add(st, t_rx)
            entry.update({
                "rate_hz_from_stamps": (len(pairs) - 1) / (stamps[-1] - stamps[0])
                if stamps[-1] > stamps[0] else math.nan,
                "missing": sum(_missing(v) for v in by_pub[topic].values()) if topic in by_pub else s.missing,
                "latency_median_ms": s.latency_percentile_ms(50),
                "latency_p95_ms": s.latency_percentile_ms(95),
                "bag_time_span_s": float(rx.max() - rx.min()),
                "stamp_clock_ratio": float((stamps[-1] - stamps[0]) / (rx.max() - rx.min()))
                if rx.max() > rx.min() else math.nan,
            })
        if topic in by_pub:
            entry["publishers"] = len(by_pub[topic])
        out[topic] = entry
    return out


def plot_accuracy(rep: AccuracyReport, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 3, figsize=(15, 4.5))
    if rep.matched:
        t0 = rep.t[0]
        ax[0].plot(rep.ref[:, 0], rep.ref[:, 2], "k-", lw=1, label="reference")
        ax[0].plot(rep.est[:, 0], rep.est[:, 2], "r.", ms=2, label="VPS")
        ax[1].plot(rep.t - t0, 100 * rep.pos_err_m, "b.", ms=2)
        ax[2].plot(rep.range_m, 100 * rep.pos_err_m, "g.", ms=2)
    ax[0].set(title="target in camera frame (x-z, top view)", xlabel="x right (m)", ylabel="z forward (m)")
    ax[0].legend()
    ax[0].axis("equal")
    ax[1].set(title="position error over time", xlabel="time (s)", ylabel="error (cm)")
    ax[2].set(title="position error vs range", xlabel="range (m)", ylabel="error (cm)")
    for a in ax:
        a.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
