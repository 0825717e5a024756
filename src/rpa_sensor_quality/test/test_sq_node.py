"""sensor_quality_node in a real rclpy graph: service round trips, the bad-request matrix, names, parameters."""

from __future__ import annotations

import math
import subprocess
import textwrap

import numpy as np
import pytest
from rpa_common.testing import call_service, node_process, resolve, ros_context, set_parameters

from rpa_sensor_quality.criteria import TARGETS, get_criteria
from rpa_sensor_quality.envelope import MAX_GRID_POINTS, envelope, point
from rpa_sensor_quality.optics import Camera, target_size

pytestmark = pytest.mark.ros

MAVIC = Camera(5472, 3648, 77.0, camera_id="dji_mavic_2_pro")
BIRD = TARGETS["least_sandpiper"]


@pytest.fixture(scope="module")
def graph(sq_clients):
    with node_process("rpa_sensor_quality", "sensor_quality_node") as proc, ros_context("sq_client") as node:
        clients = sq_clients(node)
        clients["node"] = node
        yield proc, clients
        assert proc.poll() is None, "".join(proc.output_lines)


def test_envelope_round_trip_matches_the_library(graph, envelope_request):
    _, clients = graph
    res = call_service(clients["envelope"], envelope_request())
    assert res.success, res.message
    ref = envelope(MAVIC, BIRD, get_criteria(), np.linspace(1, 60, 30), np.linspace(0, 40, 20), 0.5)
    assert list(res.tasks) == list(ref.tasks) and res.threshold_unit == "cycles"
    np.testing.assert_allclose(res.altitude_m, ref.altitude_m)
    np.testing.assert_allclose(res.ground_range_m, ref.ground_range_m)
    prob = np.frombuffer(res.probability, dtype=np.float32).reshape(3, 30, 20)
    np.testing.assert_allclose(prob, ref.probability, atol=1e-6)
    np.testing.assert_allclose(np.asarray(res.gsd_avg_m).reshape(30, 20), ref.gsd_avg_m, rtol=1e-6)
    np.testing.assert_allclose(res.max_altitude_m, [lim.max_altitude_m for lim in ref.limits])
    np.testing.assert_allclose(res.max_ground_range_m, [lim.max_ground_range_m for lim in ref.limits])
    high = np.asarray(res.limit_altitude_high_m).reshape(3, 20)
    np.testing.assert_allclose(high, [lim.limit_high_m for lim in ref.limits], equal_nan=True)
    assert res.footprint_width_m[2] == pytest.approx(2 * res.max_altitude_m[2] * math.tan(math.radians(38.5)))
    assert res.vfov_deg == pytest.approx(MAVIC.vfov_deg) and res.image_width_px == 5472
    assert res.target_critical_dimension_m == pytest.approx(BIRD.critical_dimension_m)


def test_envelope_explicit_specs_dori_fixed_look(graph, envelope_request):
    _, clients = graph
    res = call_service(clients["envelope"], envelope_request(
        camera_id="", image_width_px=2592, image_height_px=1944, hfov_deg=53.5, criteria="dori",
        tasks=["identification"], fixed_look_angle=True, look_angle_deg=30.0))
    assert res.success, res.message
    assert res.threshold_unit == "px/m" and list(res.task_thresholds) == [250.0]
    ref = envelope(Camera(2592, 1944, 53.5), BIRD, get_criteria("dori", ["identification"]),
                   np.linspace(1, 60, 30), np.linspace(0, 40, 20), 0.5, 30.0)
    np.testing.assert_array_equal(np.asarray(res.probability).reshape(1, 30, 20), ref.probability)


def test_point_round_trip(graph, point_request):
    _, clients = graph
    res = call_service(clients["point"], point_request(criteria="johnson"))
    assert res.success, res.message
    ref = point(MAVIC, 10.0, 5.0, None, BIRD, get_criteria("johnson"))
    assert res.gsd_h_m == pytest.approx(float(ref.gsd.h_m)) and res.gsd_v_m == pytest.approx(float(ref.gsd.v_m))
    assert res.look_angle_deg == pytest.approx(math.degrees(math.atan2(5, 10)))
    assert res.cycles == pytest.approx(ref.cycles)
    assert list(res.probability) == pytest.approx([ref.probability[t] for t in ref.criteria.tasks])
    assert res.footprint_far_m == pytest.approx(ref.footprint.far_m)
    assert res.footprint_area_m2 == pytest.approx(ref.footprint.area_m2)


def test_size_round_trip(graph, size_request):
    _, clients = graph
    res = call_service(clients["size"], size_request())
    assert res.success, res.message
    ref = target_size(MAVIC, 64.0, 23.0, 5.0)
    assert (res.width_m, res.height_m) == pytest.approx((ref.width_m, ref.height_m))


NAN = float("nan")
BAD_ENVELOPES = [
    ({"camera_id": "nope"}, "unknown camera 'nope'"),
    ({"image_width_px": 100}, "not both"),
    ({"camera_id": ""}, "no camera"),
    ({"camera_id": "", "image_width_px": 100, "image_height_px": 100, "hfov_deg": 180.0}, "hfov_deg"),
    ({"camera_id": "", "image_width_px": 100, "image_height_px": 100, "hfov_deg": NAN}, "finite"),
    ({"camera_id": "", "image_width_px": 0, "image_height_px": 100, "hfov_deg": 60.0}, "image width and height"),
    ({"target_height_m": -0.078}, "target height_m must be > 0"),
    ({"target_width_m": 0.0}, "target width_m must be > 0"),
    ({"target_width_m": math.inf}, "finite"),
    ({"criteria": "nope"}, "unknown criteria"),
    ({"tasks": ["observation"]}, "unknown task"),
    ({"tasks": ["detection", "detection"]}, "repeated"),
    ({"tasks": ["detection"], "n50_cycles": [1.0, 2.0]}, "one per task"),
    ({"n50_cycles": [1.0]}, "need the tasks"),
    ({"altitude_steps": 0}, "empty grid"),
    ({"ground_range_steps": 0}, "empty grid"),
    ({"altitude_min_m": 0.0}, "must be > 0"),
    ({"altitude_min_m": NAN}, "finite"),
    ({"altitude_max_m": 0.5}, "below its min"),
    ({"ground_range_min_m": -5.0}, "must be >= 0"),
    ({"required_probability": 0.0}, "required_probability"),
    ({"required_probability": 1.0}, "required_probability"),
    ({"required_probability": NAN}, "required_probability"),
    ({"fixed_look_angle": True, "look_angle_deg": 90.0}, "look_angle_deg"),
    ({"look_angle_deg": 30.0}, "fixed_look_angle is false"),
    ({"altitude_steps": 3000, "ground_range_steps": 3000}, "exceeds the limit"),
]


@pytest.mark.parametrize(("fields", "match"), BAD_ENVELOPES, ids=[m for _, m in BAD_ENVELOPES])
def test_bad_envelope_requests_fail_cleanly(graph, fields, match, envelope_request):
    proc, clients = graph
    res = call_service(clients["envelope"], envelope_request(**fields))
    assert not res.success and match in res.message, res.message
    assert len(res.probability) == 0
    assert proc.poll() is None


BAD_OTHERS = [
    ("point", {"altitude_m": 0.0}, "altitude_m must be > 0"),
    ("point", {"altitude_m": NAN}, "finite"),
    ("point", {"ground_range_m": -1.0}, "ground_range_m must be >= 0"),
    ("point", {"target_height_m": 0.0}, "target height_m"),
    ("size", {"bbox_width_px": -1.0}, "bbox_width_px"),
    ("size", {"bbox_height_px": 1e6}, "larger than the image"),
    ("size", {"camera_id": "", "hfov_deg": 60.0}, "image width and height"),
]


@pytest.mark.parametrize(("service", "fields", "match"), BAD_OTHERS, ids=[f"{s}-{m}" for s, _, m in BAD_OTHERS])
def test_bad_point_and_size_requests_fail_cleanly(graph, service, fields, match, point_request, size_request):
    _, clients = graph
    make = point_request if service == "point" else size_request
    res = call_service(clients[service], make(**fields))
    assert not res.success and match in res.message, res.message


def test_node_keeps_serving_after_bad_requests(graph, envelope_request):
    proc, clients = graph
    for fields, _ in BAD_ENVELOPES[:5]:
        assert not call_service(clients["envelope"], envelope_request(**fields)).success
    assert call_service(clients["envelope"], envelope_request()).success
    assert proc.poll() is None
    assert any("rejected" in line for line in proc.output_lines)


def test_namespace_and_user_camera_database(tmp_path, sq_clients, point_request):
    db = tmp_path / "cams.yaml"
    db.write_text(textwrap.dedent("""\
        cameras:
          test_cam:
            image_width_px: 1000
            image_height_px: 500
            hfov_deg: 60.0
        """))
    with node_process("rpa_sensor_quality", "sensor_quality_node", args=["--ros-args", "-r", "__ns:=/uav1"],
                      params={"camera_db_file": str(db)}) as proc, ros_context("sq_ns_client") as node:
        clients = sq_clients(node, "/uav1/sensor_quality")
        res = call_service(clients["point"], point_request(camera_id="test_cam"))
        assert res.success, res.message + "".join(proc.output_lines)
        assert res.hfov_deg == 60.0 and res.camera_id == "test_cam"
        names = dict(node.get_service_names_and_types())
        assert names["/uav1/sensor_quality/envelope"] == ["rpa_interfaces/srv/SensorQualityEnvelope"]


def test_bad_camera_db_parameter_exits_2_with_one_line():
    proc = subprocess.run([resolve("rpa_sensor_quality", "sensor_quality_node"), "--ros-args", "-p",
                           "camera_db_file:=/nonexistent/cams.yaml"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    err = [line for line in proc.stderr.strip().splitlines() if line]
    assert len(err) == 1 and "camera database not found" in err[0] and "Traceback" not in proc.stderr


def test_set_parameters_live_limit_applies_read_only_and_out_of_range_are_refused(graph, envelope_request):
    """`ros2 param set` through /sensor_quality/set_parameters."""
    proc, clients = graph
    node = clients["node"]
    assert call_service(clients["envelope"], envelope_request()).success
    (r,) = set_parameters(node, "/sensor_quality", {"camera_db_file": "/tmp/other.yaml"})
    assert not r.successful and "read-only" in r.reason
    (r,) = set_parameters(node, "/sensor_quality", {"max_grid_points": 0})
    assert not r.successful and "out of range" in r.reason
    try:
        (r,) = set_parameters(node, "/sensor_quality", {"max_grid_points": 10})
        assert r.successful, r.reason
        res = call_service(clients["envelope"], envelope_request())  # the default grid is larger than 10 points
        assert not res.success and "limit of 10 points" in res.message, res.message
    finally:
        (r,) = set_parameters(node, "/sensor_quality", {"max_grid_points": MAX_GRID_POINTS})
    assert r.successful and call_service(clients["envelope"], envelope_request()).success
    assert proc.poll() is None
