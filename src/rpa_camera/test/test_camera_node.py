"""camera_node in its own process, observed through a real rclpy graph from this one."""

from __future__ import annotations

import itertools
import math
import subprocess
from pathlib import Path

import cv2
import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rpa_common.qos import RELIABLE_QOS, SENSOR_QOS
from rpa_common.stamps import header_stamp_ns
from rpa_common.testing import node_process, resolve, ros_context, set_parameters, wait_for
from sensor_msgs.msg import CameraInfo, Image

from rpa_camera.camera_model import CameraModel
from rpa_camera.image_codec import image_to_array

pytestmark = pytest.mark.ros


def _run_node(*params: str) -> tuple[int, list[str]]:
    cmd = [resolve("rpa_camera", "camera_node"), "--ros-args"] + [x for p in params for x in ("-p", p)]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    return r.returncode, [line for line in (r.stdout + r.stderr).splitlines() if line.strip()]


def test_missing_device_exits_2_with_one_clear_line() -> None:
    rc, lines = _run_node("source:=/dev/video99")
    assert rc == 2
    assert len(lines) == 1, lines
    assert lines[0].startswith("camera_node: error: camera device /dev/video99 does not exist")


@pytest.mark.parametrize(("param", "match"), [
    ("fps:=500000.0", "parameter 'fps' is 500000.0; it must be <= 1000.0"),
    ("fps:=30", "parameter 'fps' must be a float, got 30, an integer; write 30.0"),
    ("encoding:=yuv422", "parameter 'encoding' is 'yuv422'; expected one of mono8"),
    ("camera_info_url:=/nonexistent/cam.yaml", "camera_info file not found: /nonexistent/cam.yaml"),
    ("source:=/nonexistent/clip.avi", "camera source not found: /nonexistent/clip.avi"),
])
def test_bad_start_up_settings_exit_2_with_one_line(param: str, match: str, tmp_path: Path) -> None:
    cv2.imwrite(str(tmp_path / "f.png"), np.zeros((24, 32, 3), np.uint8))  # a source that needs no rpa_sim
    rc, lines = _run_node(f"source:={tmp_path}", param)
    assert rc == 2 and len(lines) == 1 and match in lines[0], lines


COLOURS_BGR = [(10, 20, 30), (200, 100, 50), (0, 255, 128)]


def test_folder_source_publishes_image_and_camera_info(tmp_path: Path) -> None:
    folder = tmp_path / "frames"
    folder.mkdir()
    for i, bgr in enumerate(COLOURS_BGR):
        cv2.imwrite(str(folder / f"f{i}.png"), np.full((48, 64, 3), bgr, np.uint8))
    model = CameraModel.from_fov(64, 48, 60.0, D=(-0.1, 0.01, 0.001, -0.002, 0.0), camera_name="test_cam")
    yaml_path = model.save(tmp_path / "cam.yaml")
    params = {"source": str(folder), "fps": 20.0, "width": 32, "height": 24, "encoding": "rgb8",
              "frame_id": "test_optical_frame", "camera_info_url": f"file://{yaml_path}"}
    images: list[Image] = []
    infos: list[CameraInfo] = []
    diags: list[DiagnosticArray] = []
    with ros_context("camera_node_test") as node:
        node.create_subscription(Image, "camera/image_raw", images.append, SENSOR_QOS)
        node.create_subscription(CameraInfo, "camera/camera_info", infos.append, SENSOR_QOS)
        node.create_subscription(DiagnosticArray, "/diagnostics", diags.append, RELIABLE_QOS)

        def camera_status() -> list:
            return [s for d in diags for s in d.status if s.name == "camera_node: camera"]

        with node_process("rpa_camera", "camera_node", params=params) as proc:
            ok = wait_for(lambda: len(images) >= 8 and len(infos) >= 8 and len(camera_status()) >= 2, 40.0)
            assert ok, "\n".join(proc.output_lines)
        assert proc.returncode == 0  # a clean stop on SIGINT

    rgb_refs = [tuple(reversed(c)) for c in COLOURS_BGR]
    seen = []
    for img in images:
        assert (img.width, img.height, img.encoding, img.step) == (32, 24, "rgb8", 96)
        assert img.header.frame_id == "test_optical_frame"
        a = image_to_array(img)
        colour = tuple(int(v) for v in a[0, 0])
        assert (a == a[0, 0]).all() and colour in rgb_refs
        seen.append(rgb_refs.index(colour))
    assert set(seen) == {0, 1, 2}
    assert sum((b - a) % 3 == 1 for a, b in itertools.pairwise(seen)) >= len(seen) // 2  # in order
    stamps = [header_stamp_ns(i) for i in images]
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)

    by_stamp = {header_stamp_ns(i): i for i in infos}
    matched = [by_stamp[s] for s in stamps if s in by_stamp]
    assert matched, "no camera_info shares a stamp with an image"
    info = matched[0]
    assert (info.width, info.height, info.header.frame_id) == (32, 24, "test_optical_frame")
    assert info.distortion_model == "plumb_bob"
    np.testing.assert_allclose(info.d, model.D)
    # the YAML is for 64x48 and the images 32x24: K is scaled about pixel centres
    fx = 32 / (2 * math.tan(math.radians(30.0)))
    np.testing.assert_allclose(info.k, [fx, 0, (31.5 + 0.5) * 0.5 - 0.5, 0, fx, (23.5 + 0.5) * 0.5 - 0.5, 0, 0, 1])

    values = {kv.key: kv.value for kv in camera_status()[-1].values}
    for key in ("frames", "fps", "drops", "reconnects", "read failures", "source"):
        assert key in values, values
    assert int(values["frames"]) > 0 and float(values["fps"]) > 0


def test_set_parameters_refuses_read_only_and_applies_stall_timeout_live(tmp_path: Path) -> None:
    """`ros2 param set` through /camera_node/set_parameters: a read-only parameter is refused with a
    reason (not "set" and ignored); the live stall_timeout_s shows in /diagnostics; out of range is refused."""
    folder = tmp_path / "frames"
    folder.mkdir()
    cv2.imwrite(str(folder / "f0.png"), np.zeros((24, 32, 3), np.uint8))
    diags: list[DiagnosticArray] = []
    with ros_context("camera_node_params_test") as node:
        node.create_subscription(DiagnosticArray, "/diagnostics", diags.append, RELIABLE_QOS)

        def stall_timeouts() -> list[str]:
            return [kv.value for d in list(diags) for s in d.status if s.name == "camera_node: camera"
                    for kv in s.values if kv.key == "stall timeout s"]

        with node_process("rpa_camera", "camera_node", params={"source": str(folder), "fps": 10.0}) as proc:
            assert wait_for(stall_timeouts, 40.0), "\n".join(proc.output_lines)
            assert float(stall_timeouts()[-1]) == 2.0
            (r,) = set_parameters(node, "/camera_node", {"fps": 20.0})
            assert not r.successful and "read-only" in r.reason and "fps" in r.reason
            (r,) = set_parameters(node, "/camera_node", {"stall_timeout_s": 7.5})
            assert r.successful, r.reason
            assert wait_for(lambda: float(stall_timeouts()[-1]) == 7.5, 20.0), stall_timeouts()[-3:]
            (r,) = set_parameters(node, "/camera_node", {"stall_timeout_s": 99999.0})
            assert not r.successful and "out of range" in r.reason
            diags.clear()
            assert wait_for(lambda: len(stall_timeouts()) >= 2, 20.0)
            assert float(stall_timeouts()[-1]) == 7.5
