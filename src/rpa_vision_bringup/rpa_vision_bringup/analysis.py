"""Post-flight analysis of a recorded bag (pure Python + numpy; plots with matplotlib).

What it answers, in the spirit of evo (core metrics apart from I/O and plotting):

- per topic: messages, rate from the header stamps, gaps, and the receive latency
  (bag time - header stamp);
- VPS accuracy: ``vps/target/pose`` against the simulator's (or a motion-capture
  system's) ``camera/ground_truth/target_pose``, associated by header stamp — both
  carry the stamp of the image they describe, so association is exact; a tolerance
  handles a reference with its own clock. Position error, rotation error, percent of
  range, binned by range (the thesis's Table 6.8 analogue);
- VPS track: detections, resets (``vps/status``).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from rpa_common.rotations import quaternion_angle
from rpa_common.stamps import header_stamp_s

from rpa_vision_bringup.stats import StreamStats

VPS_POSE = "/vps/target/pose"
GROUND_TRUTH = "/camera/ground_truth/target_pose"
VPS_STATUS = "/vps/status"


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

    def summary(self) -> dict[str, Any]:
        def stat(x: np.ndarray, f: Any) -> float:
            return round(float(f(x)), 5) if x.size else math.nan

        return {
            "reference_frames": self.reference_frames,
            "estimates": self.estimates,
            "matched": self.matched,
            "detection_rate": round(self.matched / self.reference_frames, 4) if self.reference_frames else math.nan,
            "position_error_mean_m": stat(self.pos_err_m, np.mean),
            "position_error_median_m": stat(self.pos_err_m, np.median),
            "position_error_max_m": stat(self.pos_err_m, np.max),
            "rotation_error_mean_deg": stat(self.rot_err_deg, np.mean),
            "percent_of_range_mean": stat(100 * self.pos_err_m / np.maximum(self.range_m, 1e-9), np.mean),
            "bins": self.bins,
        }


def accuracy(est: PoseSeries, ref: PoseSeries, tol_s: float = 1e-3, bin_m: float = 0.5) -> AccuracyReport:
    """Errors of ``est`` against ``ref`` (same frame), associated by stamp, binned by range."""
    ia, ib = associate(est.t, ref.t, tol_s)
    pe, pr = est.p[ia], ref.p[ib]
    rng = np.linalg.norm(pr, axis=1)
    err = np.linalg.norm(pe - pr, axis=1)
    rot = np.degrees(quaternion_angle(est.q[ia], ref.q[ib])) if ia.size else np.zeros(0)
    bins = []
    if ref.t.size:
        ref_rng = np.linalg.norm(ref.p, axis=1)
        edges = np.arange(math.floor(ref_rng.min() / bin_m) * bin_m, ref_rng.max() + bin_m, bin_m)
        for lo, hi in itertools.pairwise(edges):
            n_ref = int(np.sum((ref_rng >= lo) & (ref_rng < hi)))
            sel = (rng >= lo) & (rng < hi)
            if n_ref == 0:
                continue
            e = err[sel]
            bins.append({
                "range_lo_m": round(float(lo), 3), "range_hi_m": round(float(hi), 3),
                "frames": n_ref, "detected": int(sel.sum()),
                "detection_rate": round(float(sel.sum()) / n_ref, 4),
                "mean_err_m": round(float(e.mean()), 5) if e.size else math.nan,
                "max_err_m": round(float(e.max()), 5) if e.size else math.nan,
                "percent_of_range": round(float(np.mean(100 * e / rng[sel])), 3) if e.size else math.nan,
            })
    return AccuracyReport(int(ia.size), int(ref.t.size), int(est.t.size), est.t[ia], rng, err, rot, pe, pr, bins)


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
    for s in status:
        if s.rejected_reason:
            rejected[s.rejected_reason] = rejected.get(s.rejected_reason, 0) + 1
        if s.detected and s.detector_path:
            paths[s.detector_path] = paths.get(s.detector_path, 0) + 1
    return {
        "processed_frames": n,
        "detected": detected,
        "detection_rate": round(detected / n, 4) if n else math.nan,
        "resets": int(sum((b - a) % 256 for a, b in itertools.pairwise(resets))),
        "latency_median_ms": round(float(np.median(lat)), 3) if n else math.nan,
        "rejected": rejected,
        "detector_paths": paths,
    }


def topic_stats(messages: Iterable[tuple[str, int, Any]]) -> dict[str, dict[str, Any]]:
    """Per-topic statistics from (topic, bag time ns, decoded msg) tuples."""
    per: dict[str, list[tuple[float, float]]] = {}
    counts: dict[str, int] = {}
    for topic, t_ns, msg in messages:
        counts[topic] = counts.get(topic, 0) + 1
        if hasattr(msg, "header"):
            per.setdefault(topic, []).append((header_stamp_s(msg), t_ns * 1e-9))
    out: dict[str, dict[str, Any]] = {}
    for topic, n in sorted(counts.items()):
        pairs = sorted(per.get(topic, []))
        entry: dict[str, Any] = {"messages": n}
        if len(pairs) > 1:
            stamps = np.array([p[0] for p in pairs])
            dt = np.diff(stamps)
            dt = dt[dt > 0]
            period = float(np.median(dt)) if dt.size else None
            s = StreamStats(expected_period_s=period)
            for st, rx in pairs:
                s.add(st, rx)
            entry.update({
                "rate_hz_from_stamps": round((len(pairs) - 1) / (stamps[-1] - stamps[0]), 3)
                if stamps[-1] > stamps[0] else math.nan,
                "missing": s.missing,
                "latency_median_ms": round(s.latency_percentile_ms(50), 3),
                "latency_p95_ms": round(s.latency_percentile_ms(95), 3),
            })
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
