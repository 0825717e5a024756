import json
import math

import numpy as np
import pytest

from rpa_vision_bringup import analysis as an
from rpa_vision_bringup.analyze_cli import main as analyze_main
from rpa_vision_bringup.recording import BagWriter


def brute_associate(ta, tb, tol):
    pairs = {}
    for i, a in enumerate(ta):
        j = int(np.argmin(np.abs(tb - a)))
        if abs(tb[j] - a) <= tol and (j not in pairs or abs(tb[j] - a) < abs(tb[j] - ta[pairs[j]])):
            pairs[j] = i
    return sorted((i, j) for j, i in pairs.items())


def test_associate_matches_a_brute_force_reference():
    rng = np.random.default_rng(1)
    tb = np.sort(rng.uniform(0, 10, 300))
    ta = np.sort(np.concatenate([tb[::2] + rng.normal(0, 0.002, 150), rng.uniform(0, 10, 40)]))
    ia, ib = an.associate(ta, tb, 0.004)
    assert list(zip(ia.tolist(), ib.tolist(), strict=True)) == brute_associate(ta, tb, 0.004)
    assert an.associate(np.array([]), tb, 1)[0].size == 0


def _pose_msg(store, t, xyz, q=(0, 0, 0, 1)):
    m = store.types
    stamp = m["builtin_interfaces/msg/Time"](sec=int(t), nanosec=round((t % 1) * 1e9))
    header = m["std_msgs/msg/Header"](stamp=stamp, frame_id="camera_optical_frame")
    pose = m["geometry_msgs/msg/Pose"](position=m["geometry_msgs/msg/Point"](x=xyz[0], y=xyz[1], z=xyz[2]),
                                       orientation=m["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]))
    return store.serialize_cdr(m["geometry_msgs/msg/PoseStamped"](header=header, pose=pose),
                               "geometry_msgs/msg/PoseStamped")


def test_analyze_flight_reports_known_errors_per_range_bin(tmp_path, capsys):
    bag = tmp_path / "flight"
    w = BagWriter(bag)
    store = w.store
    w.add_topic(an.GROUND_TRUTH, "geometry_msgs/msg/PoseStamped")
    w.add_topic(an.VPS_POSE, "geometry_msgs/msg/PoseStamped")
    n = 100
    for i in range(n):
        t = 50.0 + i / 30.0
        z = 0.6 + 1.8 * i / (n - 1)           # approach from 0.6 m to 2.4 m
        w.write(an.GROUND_TRUTH, int(t * 1e9) + 1_000_000, _pose_msg(store, t, (0.0, 0.0, z)))
        if i % 10 != 9:                      # every 10th frame not detected
            err = 0.01 * z                   # 1 % of range, along x
            w.write(an.VPS_POSE, int(t * 1e9) + 5_000_000, _pose_msg(store, t, (err, 0.0, z)))
    w.close()
    out = tmp_path / "ana"
    assert analyze_main([str(bag), "--out", str(out)]) == 0
    rep = json.loads((out / "report.json").read_text())
    acc = rep["accuracy"]
    assert acc["reference_frames"] == n and acc["matched"] == 90
    assert acc["detection_rate"] == pytest.approx(0.9)
    assert acc["percent_of_range_mean"] == pytest.approx(1.0, rel=1e-6)
    assert acc["rotation_error_mean_deg"] == pytest.approx(0.0, abs=1e-6)
    assert [b["range_lo_m"] for b in acc["bins"]] == [0.5, 1.0, 1.5, 2.0]
    assert sum(b["frames"] for b in acc["bins"]) == n
    assert all(b["percent_of_range"] == pytest.approx(1.0, rel=1e-6) for b in acc["bins"])
    assert rep["topics"][an.VPS_POSE]["latency_median_ms"] == pytest.approx(5.0, abs=1e-3)
    assert rep["topics"][an.GROUND_TRUTH]["rate_hz_from_stamps"] == pytest.approx(30.0, rel=1e-6)
    assert rep["topics"][an.VPS_POSE]["missing"] == 9
    assert (out / "accuracy.png").stat().st_size > 10_000
    assert "VPS accuracy: 90/100 frames matched" in capsys.readouterr().out


def test_analyze_flight_bad_input_is_one_line(tmp_path, capsys):
    assert analyze_main([str(tmp_path / "missing")]) == 2
    assert capsys.readouterr().err.strip() == f"analyze_flight: error: bag not found: {tmp_path / 'missing'}"
    (tmp_path / "notabag").mkdir()
    assert analyze_main([str(tmp_path / "notabag")]) == 2
    assert "not a rosbag2 bag" in capsys.readouterr().err


def test_track_summary_counts_processed_frames_detections_resets_and_reasons():
    from types import SimpleNamespace as NS

    def st(t, det, reset, reason="", path="roi", lat=2.0):
        return NS(header=NS(stamp=NS(sec=t, nanosec=0)), detected=det, reset_counter=reset,
                  rejected_reason=reason, detector_path=path if det else "", latency_ms=lat)

    # out of order on purpose; the counter wraps 255 -> 1 (two resets) after one at 254 -> 255
    msgs = [st(3, True, 255), st(1, True, 254), st(2, False, 254, "reprojection"), st(4, True, 1, path="full"),
            st(5, False, 1, "jump", lat=4.0)]
    s = an.track_summary(msgs)
    assert s["processed_frames"] == 5 and s["detected"] == 3 and s["detection_rate"] == pytest.approx(0.6)
    assert s["resets"] == 3
    assert s["rejected"] == {"reprojection": 1, "jump": 1} and s["detector_paths"] == {"roi": 2, "full": 1}
    assert s["latency_median_ms"] == pytest.approx(2.0)
    # p95 of [2, 2, 2, 2, 4] by linear interpolation: rank 0.95 * 4 = 3.8, between 2 and 4 -> 2 + 0.8 * 2
    assert s["latency_p95_ms"] == pytest.approx(3.6)
    assert s["latency_by_path"] == {"full": {"frames": 1, "latency_median_ms": 2.0, "latency_p95_ms": 2.0},
                                    "no pose": {"frames": 2, "latency_median_ms": 3.0, "latency_p95_ms": 3.9},
                                    "roi": {"frames": 2, "latency_median_ms": 2.0, "latency_p95_ms": 2.0}}
    assert math.isnan(an.track_summary([])["detection_rate"])
    assert math.isnan(an.track_summary([])["latency_p95_ms"]) and an.track_summary([])["latency_by_path"] == {}
