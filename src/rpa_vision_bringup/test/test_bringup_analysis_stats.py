"""Issue 13 item 8: analyze_flight's statistics, checked against numpy on the raw arrays the bag was
written from; TUM / CSV export against hand-written references; vehicle accuracy in map against an
independent frame chain (4x4 matrices written out here); sim time flagged; one bag compared with another."""

import csv
import json
import math

import numpy as np
import pytest
import yaml

from rpa_vision_bringup import analysis as an
from rpa_vision_bringup.analyze_cli import main as analyze_main
from rpa_vision_bringup.recording import BagWriter

T0 = 1_765_000_000.0  # a wall-clock epoch (Dec 2025)


def _stamped(store, t, xyz, q=(0.0, 0.0, 0.0, 1.0), frame="camera_optical_frame"):
    m = store.types
    sec = math.floor(t)
    stamp = m["builtin_interfaces/msg/Time"](sec=sec, nanosec=round((t - sec) * 1e9))
    header = m["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)
    pose = m["geometry_msgs/msg/Pose"](
        position=m["geometry_msgs/msg/Point"](x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2])),
        orientation=m["geometry_msgs/msg/Quaternion"](x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])))
    return store.serialize_cdr(m["geometry_msgs/msg/PoseStamped"](header=header, pose=pose),
                               "geometry_msgs/msg/PoseStamped")


def _write(path, series, clock=False):
    """series: {topic: [(t, xyz, q), ...]}; bag time = stamp + 4 ms."""
    w = BagWriter(path)
    for topic in series:
        w.add_topic(topic, "geometry_msgs/msg/PoseStamped")
    if clock:
        w.add_topic(an.CLOCK, "rosgraph_msgs/msg/Clock")
    for topic, rows in series.items():
        for t, xyz, q in rows:
            w.write(topic, round(t * 1e9) + 4_000_000, _stamped(w.store, t, xyz, q))
    if clock:
        m = w.store.types
        c = m["rosgraph_msgs/msg/Clock"](clock=m["builtin_interfaces/msg/Time"](sec=1, nanosec=0))
        w.write(an.CLOCK, 10**9, w.store.serialize_cdr(c, "rosgraph_msgs/msg/Clock"))
    w.close()


# ---- independent references -----------------------------------------------------------------
def _rot_rpy_deg(r, p, y):
    r, p, y = np.radians([r, p, y])
    rx = np.array([[1, 0, 0], [0, np.cos(r), -np.sin(r)], [0, np.sin(r), np.cos(r)]])
    ry = np.array([[np.cos(p), 0, np.sin(p)], [0, 1, 0], [-np.sin(p), 0, np.cos(p)]])
    rz = np.array([[np.cos(y), -np.sin(y), 0], [np.sin(y), np.cos(y), 0], [0, 0, 1]])
    return rz @ ry @ rx


def _T(R, t):
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def _quat_to_R(q):
    x, y, z, w = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _ref_stats(d):
    """Per axis and 3-D, straight from numpy on the raw differences."""
    out = {}
    for k, a in enumerate("xyz"):
        x = d[:, k]
        out[a] = {"mean": x.mean(), "rmse": np.sqrt((x ** 2).mean()), "std": x.std(), "median": np.median(x),
                  "max": np.abs(x).max()}
    n = np.sqrt((d ** 2).sum(axis=1))
    out["3d"] = {"mean": n.mean(), "rmse": np.sqrt((n ** 2).mean()), "std": n.std(), "median": np.median(n),
                 "max": n.max(), "min": n.min()}
    return out


def _assert_stats(got, want):
    for axis, vals in want.items():
        for k, v in vals.items():
            assert got[axis][k] == pytest.approx(v, rel=1e-12, abs=1e-15), (axis, k)


def _flight(n=120, seed=3, drop_every=7):
    """Ground truth approaching 0.6 -> 2.4 m with a tilt, the estimate = truth + known random errors
    of a few mm (some far below 10 um), every ``drop_every``-th frame undetected."""
    rng = np.random.default_rng(seed)
    t = T0 + np.arange(n) / 30.0
    z = np.linspace(0.6, 2.4, n)
    truth = np.stack([0.05 * np.sin(t - T0), -0.03 + 0.0 * z, z], axis=1)
    qs = [(float(np.sin(a / 2)), 0.0, 0.0, float(np.cos(a / 2))) for a in np.radians(10 * np.sin(t - T0))]
    err = rng.normal(0.0, [0.002, 0.003, 0.006], (n, 3)) + np.array([0.001, 0.0, -0.002])
    err[0] = [3.7e-6, -1.2e-6, 4.4e-6]  # below the old 10 um rounding
    keep = np.array([i % drop_every != drop_every - 1 for i in range(n)])
    return t, truth, qs, err, keep


def test_statistics_match_numpy_on_the_raw_arrays_and_are_not_rounded(tmp_path, capsys):
    t, truth, qs, err, keep = _flight()
    _write(tmp_path / "bag", {
        an.GROUND_TRUTH: [(t[i], truth[i], qs[i]) for i in range(len(t))],
        an.VPS_POSE: [(t[i], truth[i] + err[i], qs[i]) for i in range(len(t)) if keep[i]],
    })
    out = tmp_path / "ana"
    assert analyze_main([str(tmp_path / "bag"), "--out", str(out), "--csv", str(tmp_path / "m.csv"),
                         "--tum", str(tmp_path / "tum")]) == 0
    printed = capsys.readouterr().out
    rep = json.loads((out / "report.json").read_text())
    acc = rep["accuracy"]
    d = err[keep]
    assert acc["matched"] == int(keep.sum()) and acc["reference_frames"] == len(t)
    _assert_stats(acc["position_error_m"], _ref_stats(d))
    rng = np.linalg.norm(truth[keep], axis=1)
    assert acc["percent_of_range_mean"] == pytest.approx(np.mean(100 * np.linalg.norm(d, axis=1) / rng), rel=1e-12)
    # full precision: the 4.4 um error of frame 0 is there, not rounded to 0.00000 / 0.00001
    assert acc["position_error_m"]["3d"]["min"] == pytest.approx(np.linalg.norm(err[0]), rel=1e-9)
    # per 50 cm bin, from the raw arrays
    for b in acc["bins"]:
        sel = (rng >= b["range_lo_m"]) & (rng < b["range_hi_m"])
        e = np.linalg.norm(d[sel], axis=1)
        assert b["detected"] == int(sel.sum())
        assert b["rmse_m"] == pytest.approx(np.sqrt(np.mean(e ** 2)), rel=1e-12)
        assert b["mean_diff_m"] == pytest.approx(d[sel].mean(axis=0).tolist(), rel=1e-12)
    # the thesis-style table, with the thesis's figures beside ours
    th = rep["thesis_table"]
    assert th["mean_difference_m"]["z"] == pytest.approx(d[:, 2].mean(), rel=1e-12)
    ts = t[keep]
    assert th["update_rate"]["mean_hz"] == pytest.approx((ts.size - 1) / (ts[-1] - ts[0]), rel=1e-9)
    assert th["update_rate"]["min_hz"] == pytest.approx(1 / np.diff(ts).max(), rel=1e-6)  # a dropped frame: 15 Hz
    assert th["update_rate"]["thesis_mean_hz"] == 12.0
    assert [b["thesis_percent_of_range"] for b in th["bins"]] == [2.0, 3.0, 9.0, 17.0]
    assert "Thesis-style table" in printed and "thesis 1 / 12 / 42 Hz" in printed
    # CSV: one row per matched frame, the raw values back
    rows = list(csv.DictReader((tmp_path / "m.csv").open()))
    assert len(rows) == keep.sum() and {r["series"] for r in rows} == {"target"}
    got = np.array([[float(r["dx"]), float(r["dy"]), float(r["dz"])] for r in rows])
    np.testing.assert_allclose(got, d, rtol=0, atol=1e-15)
    assert float(rows[0]["stamp_s"]) == pytest.approx(t[0], abs=1e-9)
    # TUM: every pose, loadable as evo does (np.loadtxt), stamps to the ns
    tum = np.loadtxt(tmp_path / "tum" / "target_reference.tum")
    assert tum.shape == (len(t), 8)
    np.testing.assert_allclose(tum[:, 1:4], truth, rtol=0, atol=1e-15)
    np.testing.assert_allclose(tum[:, 4:], np.array(qs), rtol=0, atol=1e-15)
    assert rep["time_base"]["sim_time"] is False
    assert "vehicle accuracy skipped: needs the board placement" in printed


def test_tum_lines_are_those_written_by_hand(tmp_path):
    s = an.PoseSeries(np.array([1765000000.125, 1765000000.5]), np.array([[1.0, -2.5, 3.25], [0.1, 0.2, 0.3]]),
                      np.array([[0.0, 0.0, 0.0, 1.0], [0.5, -0.5, 0.5, 0.5]]))
    an.write_tum(str(tmp_path / "a.tum"), s)
    assert (tmp_path / "a.tum").read_text().splitlines() == [
        "# timestamp tx ty tz qx qy qz qw",
        "1765000000.125000000 1.0 -2.5 3.25 0.0 0.0 0.0 1.0",
        "1765000000.500000000 0.1 0.2 0.3 0.5 -0.5 0.5 0.5",
    ]


def test_tum_is_read_by_evo_where_installed(tmp_path):
    file_interface = pytest.importorskip("evo.tools.file_interface")
    t, truth, qs, _, _ = _flight(n=10)
    an.write_tum(str(tmp_path / "a.tum"), an.PoseSeries(t, truth, np.array(qs)))
    traj = file_interface.read_tum_trajectory_file(str(tmp_path / "a.tum"))
    np.testing.assert_allclose(traj.positions_xyz, truth)
    np.testing.assert_allclose(traj.timestamps, t)


def test_vehicle_accuracy_in_map_against_an_independent_frame_chain(tmp_path, capsys):
    cols, rows, sq = 9, 6, 0.04
    cam_xyz, cam_rpy = [0.1, -0.02, -0.05], [180.0, 0.0, -90.0]
    board_xyz, board_rpy = [2.0, 1.0, 0.0], [0.0, 0.0, 30.0]
    params = tmp_path / "vps.yaml"
    params.write_text(yaml.safe_dump({"vps_node": {"ros__parameters": {
        "board_inner_cols": cols, "board_inner_rows": rows, "board_square_size_m": sq,
        "camera_xyz_m": cam_xyz, "camera_rpy_deg": cam_rpy, "board_xyz_m": board_xyz, "board_rpy_deg": board_rpy}}}))
    # T_base_in_map = T_board_in_map @ T_target_in_board @ inv(T_target_in_cam) @ inv(T_cam_in_base)
    flip = np.diag([1.0, -1.0, -1.0])
    centre = np.array([(cols - 1) * sq / 2, (rows - 1) * sq / 2, 0.0])
    t_in_board = _T(flip, -flip @ centre)
    board_in_map = _T(_rot_rpy_deg(*board_rpy), board_xyz)
    cam_in_base = _T(_rot_rpy_deg(*cam_rpy), cam_xyz)
    t, truth, qs, err, keep = _flight(n=60)
    vtruth = np.array([(board_in_map @ t_in_board @ np.linalg.inv(_T(_quat_to_R(qs[i]), truth[i]))
                        @ np.linalg.inv(cam_in_base))[:3, 3] for i in range(len(t))])
    vq = (0.0, 0.0, 0.0, 1.0)  # the estimate's orientation is not under test here
    _write(tmp_path / "bag", {
        an.GROUND_TRUTH: [(t[i], truth[i], qs[i]) for i in range(len(t))],
        an.VPS_POSE: [(t[i], truth[i], qs[i]) for i in range(len(t)) if keep[i]],
        an.VPS_VEHICLE: [(t[i], vtruth[i] + err[i], vq) for i in range(len(t)) if keep[i]],
    })
    assert analyze_main([str(tmp_path / "bag"), "--out", str(tmp_path / "ana"), "--vps-params", str(params),
                         "--tum", str(tmp_path / "tum")]) == 0
    printed = capsys.readouterr().out
    rep = json.loads((tmp_path / "ana" / "report.json").read_text())
    va = rep["vehicle_accuracy"]
    assert va["matched"] == int(keep.sum())
    for axis, vals in _ref_stats(err[keep]).items():
        for k, v in vals.items():
            assert va["position_error_m"][axis][k] == pytest.approx(v, rel=1e-9, abs=1e-12), (axis, k)
    np.testing.assert_allclose(np.loadtxt(tmp_path / "tum" / "vehicle_reference.tum")[:, 1:4], vtruth, atol=1e-12)
    assert "VPS vehicle accuracy (base_link in map)" in printed
    assert not any("vehicle" in s for s in rep["skipped"])


def test_sim_time_bags_flag_latency_and_wall_clock_bags_do_not(tmp_path, capsys):
    t = 100.0 + np.arange(20) / 30.0
    rows = [(x, (0.0, 0.0, 1.0), (0.0, 0.0, 0.0, 1.0)) for x in t]
    wall = [(T0 + x, xyz, q) for x, xyz, q in rows]
    _write(tmp_path / "clock", {an.VPS_POSE: wall}, clock=True)
    assert analyze_main([str(tmp_path / "clock"), "--out", str(tmp_path / "a1")]) == 0
    text = capsys.readouterr().out
    rep = json.loads((tmp_path / "a1" / "report.json").read_text())
    assert rep["time_base"] == {"sim_time": True, "why": "the bag holds /clock"}
    assert rep["topics"][an.VPS_POSE]["latency_meaningful"] is False
    assert "receive latency skipped: not meaningful on a sim-time bag" in text and "sim time" in text
    _write(tmp_path / "near0", {an.VPS_POSE: rows})
    assert analyze_main([str(tmp_path / "near0"), "--out", str(tmp_path / "a2")]) == 0
    rep = json.loads((tmp_path / "a2" / "report.json").read_text())
    assert rep["time_base"]["sim_time"] is True and "near 0" in rep["time_base"]["why"]
    _write(tmp_path / "wall", {an.VPS_POSE: wall})
    capsys.readouterr()
    assert analyze_main([str(tmp_path / "wall"), "--out", str(tmp_path / "a3")]) == 0
    text = capsys.readouterr().out
    rep = json.loads((tmp_path / "a3" / "report.json").read_text())
    assert rep["time_base"]["sim_time"] is False and "latency_meaningful" not in rep["topics"][an.VPS_POSE]
    assert rep["topics"][an.VPS_POSE]["latency_median_ms"] == pytest.approx(4.0, abs=1e-3)
    assert "sim time" not in text


def test_stamps_slower_than_the_recorders_clock_are_sim_time_and_unset_stamps_have_no_latency(tmp_path):
    """sim_flight's bags: the sim clock starts at the wall-clock time and runs at 0.85x real time while
    the recorder stamps receipt on the wall clock; the 'latency' grows to 0.5 s and means nothing."""
    w = BagWriter(tmp_path / "bag")
    w.add_topic(an.VPS_POSE, "geometry_msgs/msg/PoseStamped")
    w.add_topic("/unstamped", "geometry_msgs/msg/PoseStamped")
    for i in range(90):
        rx = T0 + i / 30.0
        w.write(an.VPS_POSE, round(rx * 1e9), _stamped(w.store, T0 + 0.85 * i / 30.0, (0, 0, 1)))
        w.write("/unstamped", round(rx * 1e9), _stamped(w.store, 0.0, (0, 0, 1)))
    w.close()
    assert analyze_main([str(tmp_path / "bag"), "--out", str(tmp_path / "a")]) == 0
    rep = json.loads((tmp_path / "a" / "report.json").read_text())
    assert rep["time_base"]["sim_time"] is True and "0.850x the recorder's clock" in rep["time_base"]["why"]
    assert rep["topics"][an.VPS_POSE]["stamp_clock_ratio"] == pytest.approx(0.85, rel=1e-6)
    un = rep["topics"]["/unstamped"]
    assert un["unstamped"] == 90 and "latency_median_ms" not in un and "missing" not in un


def test_compare_a_replay_with_the_recorded_run_frame_by_frame(tmp_path, capsys):
    t, truth, qs, err, keep = _flight(n=90)
    old = {an.VPS_POSE: [(t[i], truth[i], qs[i]) for i in range(len(t)) if keep[i]],
           an.VPS_VEHICLE: [(t[i], truth[i] * 2, qs[i]) for i in range(len(t))]}
    both = keep & (np.arange(len(t)) % 5 != 0)  # the new run lost some frames the old had
    extra = ~keep                                  # and found the ones the old missed
    new_t = both | extra
    new = {an.VPS_POSE: [(t[i], truth[i] + err[i], qs[i]) for i in range(len(t)) if new_t[i]],
           an.VPS_VEHICLE: [(t[i], truth[i] * 2 + err[i] / 2, qs[i]) for i in range(len(t))]}
    _write(tmp_path / "old", old)
    _write(tmp_path / "new", new)
    assert analyze_main([str(tmp_path / "new"), "--out", str(tmp_path / "a"), "--compare", str(tmp_path / "old")]) == 0
    printed = capsys.readouterr().out
    c = json.loads((tmp_path / "a" / "report.json").read_text())["compare"]
    assert c["old_bag"] == str(tmp_path / "old")
    assert (c["target"]["both"], c["target"]["only_new"], c["target"]["only_old"]) == (
        int(both.sum()), int(extra.sum()), int((keep & ~both).sum()))
    _assert_stats(c["target"]["position_difference_m"], _ref_stats(err[both]))
    assert c["target"]["rotation_difference_deg"]["max"] == pytest.approx(0.0, abs=1e-6)
    _assert_stats(c["vehicle"]["position_difference_m"], _ref_stats(err / 2))
    assert "Compared with" in printed


def test_vps_params_without_a_board_is_one_line(tmp_path, capsys):
    _write(tmp_path / "bag", {an.VPS_POSE: [(T0, (0, 0, 1), (0, 0, 0, 1))]})
    (tmp_path / "p.yaml").write_text("vps_node:\n  ros__parameters:\n    board_xyz_m: [0, 0, 0]\n")
    assert analyze_main([str(tmp_path / "bag"), "--vps-params", str(tmp_path / "p.yaml")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "lack board_inner_cols" in err and "Traceback" not in err
