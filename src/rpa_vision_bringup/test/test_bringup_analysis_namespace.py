"""analyze_flight in a namespaced bring-up: its topics resolve in the pipeline's namespace."""

import json

import pytest

from rpa_common import names
from rpa_vision_bringup import analysis as an
from rpa_vision_bringup.analyze_cli import main as analyze_main
from rpa_vision_bringup.recording import BagWriter

POSE = "geometry_msgs/msg/PoseStamped"


def _pose_msg(store, t, xyz):
    m = store.types
    stamp = m["builtin_interfaces/msg/Time"](sec=int(t), nanosec=round((t % 1) * 1e9))
    header = m["std_msgs/msg/Header"](stamp=stamp, frame_id=names.CAMERA_FRAME)
    pose = m["geometry_msgs/msg/Pose"](position=m["geometry_msgs/msg/Point"](x=xyz[0], y=xyz[1], z=xyz[2]),
                                       orientation=m["geometry_msgs/msg/Quaternion"](x=0, y=0, z=0, w=1))
    return store.serialize_cdr(m[POSE](header=header, pose=pose), POSE)


def _fleet_bag(path, errors_m):
    """One bag holding, per namespace, 30 ground-truth frames at 1.5 m and VPS poses off by x."""
    w = BagWriter(path)
    for ns in errors_m:
        for rel in (names.CAMERA_GROUND_TRUTH, names.VPS_TARGET_POSE):
            w.add_topic(names.resolve(rel, ns), POSE)
    for i in range(30):
        t = 100.0 + i / 30.0
        for ns, err in errors_m.items():
            w.write(names.resolve(names.CAMERA_GROUND_TRUTH, ns), int(t * 1e9), _pose_msg(w.store, t, (0, 0, 1.5)))
            w.write(names.resolve(names.VPS_TARGET_POSE, ns), int(t * 1e9) + 1000, _pose_msg(w.store, t, (err, 0, 1.5)))
    w.close()


def test_bag_namespaces_and_flight_topics():
    topics = ["/uav1/vps/target/pose", "/uav1/camera/ground_truth/target_pose", "/uav2/vps/vehicle/pose",
              "/diagnostics", "/tf"]
    assert an.bag_namespaces(topics) == ["/uav1", "/uav2"]
    assert an.bag_namespaces(["/vps/target/pose"]) == [""]
    assert an.flight_topics("uav1").estimate == "/uav1/vps/target/pose"
    assert an.flight_topics("").reference == an.GROUND_TRUTH


def test_analysis_finds_the_only_namespace(tmp_path, capsys):
    _fleet_bag(tmp_path / "b", {"/uav1": 0.03})
    assert analyze_main([str(tmp_path / "b"), "--out", str(tmp_path / "o")]) == 0
    rep = json.loads((tmp_path / "o" / "report.json").read_text())
    assert rep["accuracy"]["matched"] == 30
    assert rep["accuracy"]["position_error_mean_m"] == pytest.approx(0.03, abs=1e-9)
    assert "analysing namespace /uav1" in capsys.readouterr().out


def test_a_fleet_bag_needs_the_namespace_and_each_gives_its_own_accuracy(tmp_path, capsys):
    _fleet_bag(tmp_path / "b", {"/uav1": 0.01, "/uav2": 0.05})
    assert analyze_main([str(tmp_path / "b"), "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "several namespaces (/uav1, /uav2): choose one with --namespace" in err and "Traceback" not in err
    for ns, want in (("uav1", 0.01), ("/uav2", 0.05)):
        out = tmp_path / ns.strip("/")
        assert analyze_main([str(tmp_path / "b"), "--namespace", ns, "--out", str(out)]) == 0
        rep = json.loads((out / "report.json").read_text())
        assert rep["accuracy"]["position_error_mean_m"] == pytest.approx(want, abs=1e-9)
    assert analyze_main([str(tmp_path / "b"), "--namespace", "1bad", "--out", str(tmp_path / "y")]) == 2
    assert "--namespace" in capsys.readouterr().err
    # a namespace the bag does not hold: exit 2 naming those it does (it used to report "skipped", exit 0)
    for wrong in ("uav3", "/"):
        assert analyze_main([str(tmp_path / "b"), "--namespace", wrong, "--out", str(tmp_path / "z")]) == 2
        err = capsys.readouterr().err
        assert "has no pipeline there; its namespaces: /uav1, /uav2" in err and "Traceback" not in err, err
        assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "z").exists()


def test_compare_finds_the_old_bags_own_namespace(tmp_path):
    # a /uav1 flight replayed through a root-namespace vps_node: compared topic by topic
    _fleet_bag(tmp_path / "old", {"/uav1": 0.01})
    _fleet_bag(tmp_path / "new", {"": 0.03})
    out = tmp_path / "o"
    assert analyze_main([str(tmp_path / "new"), "--compare", str(tmp_path / "old"), "--out", str(out)]) == 0
    cmp = json.loads((out / "report.json").read_text())["compare"]["target"]
    assert cmp["both"] == 30 and cmp["only_new"] == cmp["only_old"] == 0, cmp
    assert cmp["position_difference_m"]["x"]["mean"] == pytest.approx(0.02, abs=1e-9), cmp
