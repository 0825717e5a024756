"""camera_info_url resolution (package:// through rpa_common.package_url): the message names the URL."""

from __future__ import annotations

from pathlib import Path

import pytest
from ament_index_python.packages import get_package_share_directory

from rpa_camera.camera_node import resolve_camera_info_url
from rpa_camera.errors import CameraInfoError


def test_package_file_and_plain_urls():
    share = Path(get_package_share_directory("rpa_camera"))
    assert resolve_camera_info_url("package://rpa_camera/package.xml") == share / "package.xml"
    assert resolve_camera_info_url("file:///tmp/c.yaml") == Path("/tmp/c.yaml")
    assert resolve_camera_info_url("  ") is None


def test_an_unknown_package_or_scheme_is_one_clear_error():
    with pytest.raises(CameraInfoError, match=r"^camera_info_url package://nope/c.yaml: package 'nope' not found$"):
        resolve_camera_info_url("package://nope/c.yaml")
    with pytest.raises(CameraInfoError, match="only file://, package:// and plain paths"):
        resolve_camera_info_url("http://x/c.yaml")
